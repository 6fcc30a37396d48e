"""The calcAO estimator (../shared/docs/calcao.md), vectorised over points.

For a point p with unit normal n, radius R and s = R / 0.13::

    h_i  = (0.01 + 0.12 * i / (K - 1)) * s          i = 0 .. K-1
    occ  = sum_i max(h_i - d(p + h_i n), 0) / s * falloff**i
    ao   = clamp(1 - strength * occ, 0, 1)          [* (0.5 + 0.5 n.up) with sky]

Each term is clamped at 0 so an interpolated field that overshoots (d > h)
can't brighten a point and cancel real occlusion.  Because terms are then
non-negative, occ only grows: once strength * occ >= 1 the result is 0
whatever follows, so those points stop early (the original's ``occ > 0.35``
for strength 3).  The early stop never changes a result.

Conventions: AO 1.0 = unoccluded (as glTF's occlusionTexture); d < 0 inside.  The tap heights and
probe directions are ``geometry.taps``'s.
"""

from __future__ import annotations

import numpy as np

from aobake.core.jit import njit, prange, use_kernel
from aobake.estimators.base import AoResult
from aobake.fields import Field
from aobake.fields.grid import SdfGrid, trilinear_at
from aobake.geometry.taps import probe_directions, tap_heights


class CalcAo:
    """The estimator "calcao" (registry.ESTIMATORS): calcAO through ``occlusion.field``."""

    name = "calcao"

    def __init__(self, march=None):
        """``march``: the grid kernel (``_march``'s arguments); another backend's (the GPU's) in its place."""
        self.march = march

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult:
        return calc_ao(occlusion.field, samples.points, samples.normals, radius, taps=settings.taps,
                       falloff=settings.falloff, strength=settings.strength, sky=settings.sky,
                       up=settings.up_vector, active=samples.active, probes=settings.probes, march=self.march)


def calc_ao(field: Field, points: np.ndarray, normals: np.ndarray, radius: float, *,
            taps: int = 5, falloff: float = 0.95, strength: float = 3.0,
            sky: bool = False, up=(0.0, 1.0, 0.0), active: np.ndarray | None = None,
            probes: int = 1, lift: float = 1.0, march=None) -> AoResult:
    """calcAO at ``points`` (N, 3) along unit ``normals`` (N, 3) through the distance ``field``.

    With ``probes`` > 1, the cosine-weighted mean of calcAO along ``probe_directions``.  A
    probe tilted by t from the normal compares the distance at its tap with h cos(t), the
    tap's height above the tangent plane (``lift``), so that a plane stays unoccluded.
    """
    if probes > 1:
        dirs, weights = probe_directions(normals, probes)
        lifts = (dirs[:, :1] * normals[None, :1]).sum(axis=2)[:, 0] if len(normals) else np.ones(len(dirs))
        parts = [calc_ao(field, points, d, radius, taps=taps, falloff=falloff, strength=strength, active=active,
                         lift=float(lift), march=march) for d, lift in zip(dirs, lifts)]
        ao = sum(w * p.ao for w, p in zip(weights, parts))
        if sky:
            ao = ao * (0.5 + 0.5 * (normals @ np.asarray(up, np.float64)))
        if active is not None:
            ao[~active] = 1.0
        return AoResult(ao=ao, evaluations=sum(p.evaluations for p in parts),
                        stopped=sum(p.stopped for p in parts))
    n = len(points)
    s = radius / 0.13
    heights = tap_heights(radius, taps)
    occ = np.zeros(n)
    live = np.flatnonzero(np.ones(n, bool) if active is None else active)
    evaluations = 0
    grid = getattr(field, "main", field)  # a GridPair's main grid: its extra cells are read below
    if isinstance(grid, SdfGrid) and live.size and (march is not None or use_kernel(live.size * len(heights))):
        # (fewer taps: the loop below, the same results, without numba's start)
        evaluations, live = _fused(grid, points, normals, heights, live, occ, lift, s, falloff, strength,
                                   march or _march)
        occ[live] = 0.0  # those reached a cell only ``field`` holds (or none): the generic loop below
    weight = 1.0
    for h in heights if live.size else ():
        if live.size == 0:
            break
        d = field(points[live] + h * normals[live])
        evaluations += live.size
        occ[live] += np.maximum(h * lift - d, 0.0) * (weight / s)
        weight *= falloff
        live = live[strength * occ[live] < 1.0]
    ao = np.clip(1.0 - strength * occ, 0.0, 1.0)
    if sky:
        ao = ao * (0.5 + 0.5 * (normals @ np.asarray(up, np.float64)))
    if active is not None:
        ao[~active] = 1.0
    stopped = int(((strength * occ) >= 1.0).sum())
    return AoResult(ao=ao, evaluations=evaluations, stopped=stopped)


def _fused(grid: SdfGrid, points, normals, heights, live, occ, lift, s, falloff, strength, march):
    """calcAO of samples ``live`` through ``grid`` in one compiled pass (taps, trilinear reads and the early
    stop fused: no (N, 3) temporaries per tap); (evaluations, samples that reached a cell ``grid`` lacks).
    Operation for operation the loop of ``calc_ao`` over ``SdfGrid.__call__``: the same results."""
    missed = np.zeros(len(live), np.bool_)
    done = np.zeros(len(live), np.int64)
    lookup = grid.lookup if grid.lookup is not None else np.zeros(0, np.int32)
    march(np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals, np.float64), heights, live,
           grid.center, grid.origin, grid.cell, np.asarray(grid.shape, np.int64), grid.cells, lookup, grid.corners,
           grid.values, float(lift), float(s), float(falloff), float(strength), occ, done, missed)
    return int(done[~missed].sum()), live[missed]


@njit(cache=True, parallel=True)
def _march(points, normals, heights, live, center, origin, cell, shape, cells, lookup, corners, values, lift, s,
           falloff, strength, occ, done, missed):
    for q in prange(len(live)):
        i = live[q]
        total = 0.0
        weight = 1.0
        for k in range(len(heights)):
            h = heights[k]
            x = ((points[i, 0] + h * normals[i, 0] - center[0]) - origin[0]) / cell
            y = ((points[i, 1] + h * normals[i, 1] - center[1]) - origin[1]) / cell
            z = ((points[i, 2] + h * normals[i, 2] - center[2]) - origin[2]) / cell
            d = trilinear_at(x, y, z, shape, cells, lookup, corners, values)
            if np.isnan(d):
                missed[q] = True
                break
            done[q] += 1
            total += max(h * lift - d, 0.0) * (weight / s)
            weight *= falloff
            if not strength * total < 1.0:
                break
        occ[i] = total
