"""What every AO estimator is (``Estimator``), what it returns (``AoResult``), and the stage that runs one.

An estimator takes what occludes (``fields.occlusion.Occlusion``: the field it reads, or the triangles),
the samples (points, unit probe normals, which are active) and the settings, and returns AO per sample.
``evaluate`` runs one over a bake's samples, adding the back side of two-sided sheets: a new estimator
gets that, and every other rule of the stage, for free.

Conventions: AO 1.0 = unoccluded (as glTF's occlusionTexture); inactive samples get 1.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class AoResult:
    """AO per sample.

    ao:          (N,) float64 in [0, 1]; 1 for inactive samples.
    evaluations: field evaluations made (N * K at most; fewer after early stops).
    stopped:     samples that stopped early (their AO is 0).
    hidden:      samples the field could not see (inside a solid, or under a nearer layer), ray traced.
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

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult: ...


def evaluate(estimator: Estimator, occlusion, samples, radius: float, settings) -> AoResult:
    """The AO stage: ``estimator`` at ``samples`` along the probe normals ``occlusion`` chose.

    Samples of two-sided sheets (``occlusion.back``) get the mean of their front and back AO.
    """
    normals = samples.normals if occlusion.normals is None else occlusion.normals
    front = estimator(occlusion, dataclasses.replace(samples, normals=normals), radius, settings)
    back = occlusion.back
    if not len(back):
        return front
    behind = estimator(occlusion, dataclasses.replace(samples, points=samples.points[back], normals=-normals[back],
                                                      active=np.ones(len(back), bool), part=None), radius, settings)
    ao = front.ao.copy()
    ao[back] = 0.5 * (ao[back] + behind.ao)
    return AoResult(ao=ao, evaluations=front.evaluations + behind.evaluations, stopped=front.stopped + behind.stopped,
                    hidden=front.hidden + behind.hidden, fits=front.fits + behind.fits)


def combined(results: list[tuple[AoResult, np.ndarray]]) -> AoResult:
    """One result of several (result, samples it was active for) over the same samples (bake groups)."""
    if len(results) == 1:
        return results[0][0]
    ao = np.ones(len(results[0][0].ao))
    for result, active in results:
        ao[active] = result.ao[active]
    return AoResult(ao=ao, evaluations=sum(r.evaluations for r, _ in results),
                    stopped=sum(r.stopped for r, _ in results), hidden=sum(r.hidden for r, _ in results),
                    fits=sum((r.fits for r, _ in results), ()))
