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
    """

    ao: np.ndarray
    evaluations: int
    stopped: int
    hidden: int = 0
    fits: tuple = ()

    def __post_init__(self) -> None:
        self.ao.setflags(write=False)


class Estimator(Protocol):
    """AO at ``samples`` (``sampling.vertices.Samples``: points, unit probe normals, active) within
    ``radius``, from ``occlusion``; ``settings`` is the bake's ``BakeSettings``."""

    name: str
    # sees_hidden: bool (optional, default False): it needs no field (the ray tracer), so the stage leaves
    # the samples a field can't see to it

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult: ...
