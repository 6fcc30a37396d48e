"""Stage 4, ao: the calcAO estimate (../shared/docs/calcao.md), vectorised over points.

For a point p with unit normal n, radius R and s = R / 0.13::

    h_i  = (0.01 + 0.12 * i / (K - 1)) * s          i = 0 .. K-1
    occ  = sum_i max(h_i - d(p + h_i n), 0) / s * falloff**i
    ao   = clamp(1 - strength * occ, 0, 1)          [* (0.5 + 0.5 n.up) with sky]

Each term is clamped at 0 so an interpolated field that overshoots (d > h)
can't brighten a point and cancel real occlusion.  Because terms are then
non-negative, occ only grows: once strength * occ >= 1 the result is 0
whatever follows, so those points stop early (the original's ``occ > 0.35``
for strength 3).  The early stop never changes a result.

Conventions: AO 1.0 = unoccluded (as glTF's occlusionTexture); d < 0 inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

Field = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class AoResult:
    """AO per sample.

    ao:          (N,) float64 in [0, 1]; 1 for inactive samples.
    evaluations: field evaluations made (N * K at most; fewer after early stops).
    stopped:     samples that stopped early (their AO is 0).
    """

    ao: np.ndarray
    evaluations: int
    stopped: int

    def __post_init__(self) -> None:
        self.ao.setflags(write=False)


def tap_heights(radius: float, taps: int = 5) -> np.ndarray:
    """The K tap distances along the normal, in world units (last one = radius)."""
    s = radius / 0.13
    return (0.01 + 0.12 * np.arange(taps) / (taps - 1)) * s


def tap_points(points: np.ndarray, normals: np.ndarray, radius: float, taps: int) -> np.ndarray:
    """All tap positions, (K, N, 3): p + h_i n."""
    h = tap_heights(radius, taps)
    return points[None, :, :] + h[:, None, None] * normals[None, :, :]


def calc_ao(field: Field, points: np.ndarray, normals: np.ndarray, radius: float, *,
            taps: int = 5, falloff: float = 0.95, strength: float = 3.0,
            sky: bool = False, up=(0.0, 1.0, 0.0), active: np.ndarray | None = None) -> AoResult:
    """calcAO at ``points`` (N, 3) along unit ``normals`` (N, 3) through the distance ``field``."""
    n = len(points)
    s = radius / 0.13
    heights = tap_heights(radius, taps)
    occ = np.zeros(n)
    live = np.flatnonzero(np.ones(n, bool) if active is None else active)
    evaluations = 0
    weight = 1.0
    for h in heights:
        if live.size == 0:
            break
        d = field(points[live] + h * normals[live])
        evaluations += live.size
        occ[live] += np.maximum(h - d, 0.0) * (weight / s)
        weight *= falloff
        live = live[strength * occ[live] < 1.0]
    ao = np.clip(1.0 - strength * occ, 0.0, 1.0)
    if sky:
        ao = ao * (0.5 + 0.5 * (normals @ np.asarray(up, np.float64)))
    if active is not None:
        ao[~active] = 1.0
    stopped = int(((strength * occ) >= 1.0).sum())
    return AoResult(ao=ao, evaluations=evaluations, stopped=stopped)
