"""What every AO estimator is (``Estimator``) and what it returns (``AoResult``).

An estimator takes what occludes (``fields.occlusion.Occlusion``: the field it reads, or the triangles),
the samples (points, unit probe normals, which are active) and the settings, and returns AO per sample.
``estimators.stage.evaluate`` runs one over a bake's samples, with the rules every estimator shares (the
samples a field can't see, the back side of two-sided sheets): a new estimator gets them for free.

Conventions: AO 1.0 = unoccluded (as glTF's occlusionTexture); inactive samples get 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class AoResult:
    """AO per sample.

    ao:          (N,) float64 in [0, 1]; 1 for inactive samples.
    evaluations: field evaluations made (N * K at most; fewer after early stops).
    stopped:     samples that stopped early (their AO is 0).
    hidden:      samples the field could not see (inside a solid, or under a nearer layer), ray traced
                 (``estimators.stage``).
    fits:        the fits to ray-traced AO made (``estimators.fit.Fit.describe``), one per pass.
    bent:        (N, 3) unit bent normals (the cosine-weighted mean open direction within the radius, the
                 normal where none is open), world space; None unless ``settings.maps`` asks for them.
    thickness:   (N,) float64 in [0, 1], the mean distance into the inside over the thickness distance
                 (``estimators.thickness``); None unless asked for.
    """

    ao: np.ndarray
    evaluations: int
    stopped: int
    hidden: int = 0
    fits: tuple = ()
    bent: np.ndarray | None = None
    thickness: np.ndarray | None = None

    def __post_init__(self) -> None:
        for arr in (self.ao, self.bent, self.thickness):
            if arr is not None:
                arr.setflags(write=False)


def wants(settings, name: str) -> bool:
    """Whether the bake asks for map ``name`` ("bent-normal", "thickness") beside AO (``settings.maps``)."""
    return name in getattr(settings, "maps", ())


def unit_or(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``vectors`` (N, 3) made unit length, ``fallback``'s rows where they (nearly) vanish: a bent normal
    where no direction is open is the normal itself."""
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.where(length > 1e-9, vectors / np.maximum(length, 1e-300), fallback)


class Estimator(Protocol):
    """AO at ``samples`` (``sampling.vertices.Samples``: points, unit probe normals, active) within
    ``radius``, from ``occlusion``; ``settings`` is the bake's ``BakeSettings``."""

    name: str
    # sees_hidden: bool (optional, default False): it needs no field (the ray tracer), so the stage leaves
    # the samples a field can't see to it

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult: ...
