"""The cone estimator ("cones"): cosine-weighted AO from cones traced through the distance field.

In the spirit of Unreal's distance-field AO and of Quilez's soft shadows, deterministic (no noise)::

    for each cone k (axis w_k, half-angle a_k, weight c_k: geometry.taps.cone_set):
        at each step t_j (R/13 .. R, geometric: geometry.taps.cone_steps):
            x_j = d(p + t_j w_k) / (t_j sin a_k)          the field over the cone's radius there
        V_k = min_j disc(x_j)
    ao = sum_k c_k V_k                                    [* (0.5 + 0.5 n.up) with sky]

``disc(x)`` is the share of a disc of radius r left uncovered by a half-plane whose edge lies x r from its
centre, on the far side for x > 0: 1 - (acos x - x sqrt(1 - x^2)) / pi on [-1, 1], 1 above, 0 below.  The
surface nearest a tap is taken for a plane at distance d: the cone's cross-section there is that disc, so
a surface just grazing the cone leaves it clear, one through its axis blocks half of it, and the cone is
as visible as its narrowest point.  No cone dips below the tangent plane (``cone_set``), so an open plane
gives exactly 1; d only falls as geometry is added, and ``disc`` is monotone, so added geometry never
raises AO.  The grid holds values at every cone's taps (``geometry.taps.tap_pattern``).

What a field cannot see, rays do: the AO stage (``estimators.stage``) ray traces the samples hidden from
the field (inside a solid, under a layer nearer than the first step) for every estimator, and hands the
cones only the others.  635 of the milk truck's 3,564 vertices are such (18%); the bunny has none.

With ``fit_rays`` (``--quality best``), the cones' own values are then fitted to ray tracing on a few
samples (``estimators.fit``: one monotone curve per scene, checked on held-out samples): the cones give the
shape, the rays the level.

Bent normals (``--maps bent-normal``): the cones already say which directions are open, so the bent normal is
the visibility-weighted mean of their axes, sum_k c_k V_k w_k, normalised (the normal where every cone is
shut).  The axes are taken about their own mean's tangential part (a Fibonacci set of 9 is not exactly
symmetric), so an open plane's bent normal is the normal exactly.  Computed only when asked: the kernel is
the same, and the sum reads its ``visible`` output.
"""

from __future__ import annotations

import numpy as np

from aobake.core.jit import njit, prange
from aobake.estimators.base import AoResult, wants
from aobake.estimators.fit import FIT_SEED, fit_to_rays
from aobake.estimators.raytrace import lift_directions, point_keys, raytrace_ao
from aobake.fields.grid import SdfGrid, trilinear_at
from aobake.geometry.taps import cone_directions, cone_set, cone_steps

CHUNK = 1 << 17  # samples whose cone directions are held at once ((C, CHUNK, 3) floats)


class Cones:
    """The estimator "cones" (registry.ESTIMATORS): ``settings.cones`` cones of ``settings.cone_steps``
    reads each, through ``occlusion.field``."""

    name = "cones"

    def __init__(self, trace=None):
        """``trace``: the grid kernel (``_trace``'s arguments); another backend's (the GPU's) in its place."""
        self.trace = trace

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult:
        result = cone_ao(occlusion.field, samples.points, samples.normals, radius, cones=settings.cones,
                         steps=settings.cone_steps, active=samples.active, trace=self.trace,
                         bent=wants(settings, "bent-normal"))
        ao = result.ao.copy()
        fits = ()
        if settings.fit_rays:  # on the field's own samples: the AO stage leaves out (and ray traces) the hidden
            lift = lift_directions(samples)

            def trace(rows):
                return raytrace_ao(occlusion.vertices, occlusion.occluders, samples.points[rows],
                                   samples.normals[rows], radius, settings.fit_rays, seed=FIT_SEED,
                                   built=occlusion.rays, lift=lift[rows],
                                   keys=point_keys(samples.points[rows], occlusion.vertices)).ao
            fit = fit_to_rays(ao, np.flatnonzero(samples.active), trace, settings.fit_rays)
            ao[samples.active] = fit(ao[samples.active])
            fits = (fit.describe(),)
        if settings.sky:
            ao = ao * (0.5 + 0.5 * (samples.normals @ np.asarray(settings.up_vector, np.float64)))
            ao[~samples.active] = 1.0
        return AoResult(ao=ao, evaluations=result.evaluations, stopped=result.stopped, fits=fits, bent=result.bent)


def disc(x: np.ndarray) -> np.ndarray:
    """The uncovered share of a disc whose covering half-plane's edge lies ``x`` radii past its centre."""
    x = np.clip(x, -1.0, 1.0)
    return 1.0 - (np.arccos(x) - x * np.sqrt(1.0 - x * x)) / np.pi


def cone_ao(field, points: np.ndarray, normals: np.ndarray, radius: float, *, cones: int = 9, steps: int = 4,
            active: np.ndarray | None = None, trace=None, bent: bool = False) -> AoResult:
    """Cone-traced AO at ``points`` (N, 3) about unit ``normals`` through the distance ``field`` (the field
    alone: ``Cones`` adds a fit to rays and the sky term); with ``bent``, the bent normals too."""
    n = len(points)
    axes, weights, alpha = cone_set(cones)
    t = cone_steps(radius, steps)
    scale = 1.0 / (t[None, :] * np.sin(alpha)[:, None])  # (C, M): 1 / the cone's radius at each step
    ao = np.ones(n)
    live = np.flatnonzero(np.ones(n, bool) if active is None else active)
    grid = getattr(field, "main", field)  # a GridPair's main grid: its extra cells are read below
    evaluations = 0
    bents = normals.astype(np.float64, copy=True) if bent else None
    for start in range(0, len(live), CHUNK):
        rows = live[start:start + CHUNK]
        dirs = np.ascontiguousarray(cone_directions(normals[rows], cones))  # (the grid's own bits: cone_direction)
        p = np.ascontiguousarray(points[rows], np.float64)
        visible = np.ones((cones, len(rows)))
        missed = np.zeros(len(rows), np.bool_)
        if isinstance(grid, SdfGrid):
            lookup = grid.lookup if grid.lookup is not None else np.zeros(0, np.int32)
            (trace or _trace)(p, dirs, t, scale, grid.center, grid.origin, grid.cell, np.asarray(grid.shape, np.int64),
                   grid.cells, lookup, grid.corners, grid.values, visible, missed)
        else:
            missed[:] = True
        if missed.any():  # samples with a tap in a cell only ``field`` holds (or no grid): read it
            m = np.flatnonzero(missed)
            for k in range(cones):
                for j in range(steps):
                    d = field(p[m] + t[j] * dirs[k, m])
                    visible[k, m] = np.minimum(visible[k, m], disc(d * scale[k, j]))
        evaluations += len(rows) * cones * steps
        ao[rows] = weights @ visible
        if bent:
            bents[rows] = bent_normals(dirs, visible, weights, axes, normals[rows])
    if active is not None:
        ao[~active] = 1.0
    return AoResult(ao=np.clip(ao, 0.0, 1.0), evaluations=evaluations, stopped=0, bent=bents)


def bent_normals(dirs: np.ndarray, visible: np.ndarray, weights: np.ndarray, axes: np.ndarray,
                 normals: np.ndarray) -> np.ndarray:
    """(N, 3) unit bent normals: sum_k c_k V_k (w_k - m), m the tangential part of the axes' mean (so that
    all cones open give the normal), normalised; the normal where every cone is shut.  ``dirs`` (C, N, 3)
    world cone axes about ``normals``, ``visible`` (C, N), ``weights`` (C,), ``axes`` (C, 3) local.
    m in world space is the weighted mean of the world axes less its part along the normal (no frame
    needed).  One compiled pass (numpy's einsums took 0.27 s of a 1M-texel bake's 0.3 s here)."""
    out = np.empty((dirs.shape[1], 3))
    _bent_kernel(np.ascontiguousarray(dirs, np.float64), np.ascontiguousarray(visible, np.float64),
                 np.asarray(weights, np.float64), float((weights @ axes)[2]),
                 np.ascontiguousarray(normals, np.float64), out)
    return out


@njit(cache=True, parallel=True)
def _bent_kernel(dirs, visible, weights, lift, normals, out):
    """out[i]: ``bent_normals``'s sum for sample i, normalised (the normal where it vanishes)."""
    for i in prange(dirs.shape[1]):
        total = np.zeros(3)
        mean = np.zeros(3)
        share_sum = 0.0
        for k in range(dirs.shape[0]):
            share = weights[k] * visible[k, i]
            share_sum += share
            for a in range(3):
                total[a] += share * dirs[k, i, a]
                mean[a] += weights[k] * dirs[k, i, a]
        length = 0.0
        for a in range(3):
            total[a] -= share_sum * (mean[a] - lift * normals[i, a])
            length += total[a] * total[a]
        length = np.sqrt(length)
        for a in range(3):
            out[i, a] = total[a] / length if length > 1e-9 else normals[i, a]


@njit(cache=True, parallel=True)
def _trace(points, dirs, t, scale, center, origin, cell, shape, cells, lookup, corners, values, visible, missed):
    """``visible[k, i]``: cone k's visibility at sample i through the grid (the tap arithmetic of
    ``grid._tap_marks``, so every tap finds the cell built for it); ``missed[i]`` where one did not."""
    for i in prange(points.shape[0]):
        for k in range(dirs.shape[0]):
            v = 1.0
            for j in range(len(t)):
                h = t[j]
                x = ((points[i, 0] + h * dirs[k, i, 0] - center[0]) - origin[0]) / cell
                y = ((points[i, 1] + h * dirs[k, i, 1] - center[1]) - origin[1]) / cell
                z = ((points[i, 2] + h * dirs[k, i, 2] - center[2]) - origin[2]) / cell
                d = trilinear_at(x, y, z, shape, cells, lookup, corners, values)
                if np.isnan(d):
                    missed[i] = True
                    break
                u = min(max(d * scale[k, j], -1.0), 1.0)
                share = 1.0 - (np.arccos(u) - u * np.sqrt(1.0 - u * u)) / np.pi
                if share < v:
                    v = share
                if v <= 0.0:
                    break
            visible[k, i] = v
            if missed[i]:
                break
