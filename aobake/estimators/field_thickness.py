"""Field thickness (``--thickness-method field``; auto's with calcAO and the cones on one closed solid): how
far the inside reaches behind each sample, read from the signed distance field (negative inside), not traced.

From a point p with unit outward normal n, along each of K fixed directions w_k over the cosine lobe about -n
(``geometry.taps.thickness_set``: the cones' Fibonacci set mirrored inward, equal weights c_k = 1 / K), the
field d is read at N taps t_j = j D / N (``thickness_steps``), trilinearly from the grid of their cells
(``fields.thickness``).  The first tap where d >= 0 marks the exit, between the previous tap i (inside) and
this one, j:

- |d| is the distance to the nearest surface, so the exit lies in [t_i + |d_i|, t_j - d_j]; it is taken
  where d, interpolated linearly between the two reads, is 0 (exact where the exit's surface is plane),
  clamped into that bracket.
- Where the first tap is already outside (a wall thinner than D / N), the wall is taken parallel to the
  surface: d_1 = t_1 cos(theta_k) - w, so the exit is w / cos(theta_k) = t_1 - d_1 / cos(theta_k), in
  [0, t_1 - d_1] (exact for a slab; 0 behind a sheet, whose field is t cos(theta) there).
- **An opening**: where the bracket is empty (t_i + |d_i| > t_j - d_j, by more than the field's error,
  ``fields.thickness.slack``) the sign changed where no surface is: the winding number's 1/2 crossing,
  which spans a hole of an open mesh.  The direction has left through the opening, as a ray that escapes
  to infinity does in the ray version, and counts 0, as that ray does.
- A direction with no exit within D counts D.

thickness = sum_k c_k min(t_exit,k, D) / D.  A sphere of radius r (D >= 2r): the chord 2 r cos(theta)
(4r/3 over the cosine lobe); a slab of thickness t: 2t - t^2 / D (tests/test_maps.py, to the K directions'
own quadrature).  The grid kernel (``_march``) stops each direction at its exit, as the cones stop a cone.
"""

from __future__ import annotations

import numpy as np

from aobake.core.jit import njit, prange, use_kernel
from aobake.fields.grid import SdfGrid
from aobake.fields.trilinear import packed_at
from aobake.fields.thickness import slack, thickness_field
from aobake.geometry.taps import frame_axis, thickness_directions, thickness_set, thickness_steps

TEXEL_DIRECTIONS = 9    # a texel's (the map's neighbours read the same set about nearby normals: no noise)
VERTEX_DIRECTIONS = 32  # a vertex's: few samples, each shown (spot: 0.009 from the 1024-ray reference, as 64 rays)
STEPS = 5               # reads along each direction, D / 5 apart (an exit is interpolated between two)
CHUNK = 1 << 18         # samples read at once (the exact fields' reads: (K, steps, CHUNK) floats)


def field_thickness(exact, field, points: np.ndarray, normals: np.ndarray, distance: float, radius: float,
                    cell_ratio: float, directions: int, steps: int = STEPS,
                    active: np.ndarray | None = None) -> tuple[np.ndarray, object]:
    """((N,) thickness in [0, 1] at ``points`` about unit outward ``normals`` (0 where inactive), the field
    read): ``directions`` directions of ``steps`` reads each through the thickness field built over the
    active samples' taps from ``exact`` and the AO's ``field`` (``fields.thickness.thickness_field``)."""
    out = np.zeros(len(points))
    on = np.flatnonzero(np.ones(len(points), bool) if active is None else active)
    if not len(on):
        return out, None
    inside = thickness_field(exact, field, points[on], normals[on], distance, radius, cell_ratio, directions,
                             steps)
    t = thickness_steps(distance, steps)
    axes, weights = thickness_set(directions)
    lean = -axes[:, 2]  # cos(theta_k): each direction's cosine with -n
    gap = slack(inside, distance)
    fused = isinstance(inside, SdfGrid) and use_kernel(len(on) * directions * steps)  # (else numpy: no numba start)
    packed = inside.values[inside.corners] if fused else None  # (``packed_at``)
    for start in range(0, len(on), CHUNK):
        rows = on[start:start + CHUNK]
        p = np.ascontiguousarray(points[rows], np.float64)
        n = np.ascontiguousarray(normals[rows], np.float64)
        part = np.empty(len(rows))
        if fused:
            missed = np.zeros(len(rows), np.bool_)
            lookup = inside.lookup if inside.lookup is not None else np.zeros(0, np.int32)
            _march(p, n, axes, t, lean, weights, gap, inside.center, inside.origin, inside.cell,
                   np.asarray(inside.shape, np.int64), inside.cells, lookup, packed, part, missed)
            if missed.any():  # (every tap has its cell: the marks and the reads share their arithmetic)
                raise ValueError("field thickness read a cell its grid was not built for")
        else:
            dirs = thickness_directions(n, directions)
            reads = np.stack([np.stack([inside(p + h * dirs[k]) for h in t]) for k in range(directions)])
            part = weights @ np.minimum(_walk(reads, t, lean, gap), distance)
        out[rows] = part / distance
    return np.clip(out, 0.0, 1.0), inside


def _walk(reads: np.ndarray, t: np.ndarray, lean: np.ndarray, gap: float) -> np.ndarray:
    """(K, N) exit distances (D where none) of reads (K, steps, N) at taps ``t`` along directions of cosine
    ``lean`` with -n: the kernel's walk (``_march``), vectorised over the samples, for the exact fields and
    small grids (read by numpy: a small vertex bake starts no numba)."""
    reach = np.full((reads.shape[0], reads.shape[2]), t[-1])
    t0, d0 = np.zeros(reach.shape), np.zeros(reach.shape)
    live = np.ones(reach.shape, bool)
    for j in range(len(t)):
        d = reads[:, j]
        read = live & ~(t[j] + gap < t0 - d0)
        out = read & (d >= 0.0)
        reach[out] = _reach_numpy(t0[out], d0[out], t[j], d[out], np.broadcast_to(lean[:, None], d.shape)[out], gap)
        live &= ~out
        inside = read & (d < 0.0)
        t0[inside], d0[inside] = t[j], d[inside]
    return reach


def _reach_numpy(t0, d0, t1, d1, lean, gap):
    """``_reach`` over arrays: the same operations, the same bits."""
    low, high = t0 - d0, t1 - d1
    with np.errstate(divide="ignore", invalid="ignore"):  # (t0 = 0 rows take ``first``)
        inner = t0 + (t1 - t0) * (-d0) / (d1 - d0)
    first = np.minimum(np.maximum(t1 - d1 / lean, 0.0), np.maximum(high, 0.0))
    found = np.where(t0 == 0.0, first, np.minimum(np.maximum(inner, low), high))
    return np.where(low > high + gap, 0.0, np.where(low > high, 0.5 * (low + high), found))


@njit(cache=True, inline="always")
def _reach(t0, d0, t1, d1, lean, gap):
    """Where a direction leaves the solid between an inside read (t0, d0) (t0 = 0, d0 = 0: the surface) and
    the outside one (t1, d1): the module's rule; 0 for an opening (an empty bracket)."""
    low, high = t0 - d0, t1 - d1
    if low > high + gap:
        return 0.0
    if low > high:
        return 0.5 * (low + high)
    if t0 == 0.0:
        return min(max(t1 - d1 / lean, 0.0), max(high, 0.0))
    return min(max(t0 + (t1 - t0) * (-d0) / (d1 - d0), low), high)  # (d1 >= 0 > d0)


@njit(cache=True, parallel=True)
def _march(points, normals, axes, t, lean, weights, gap, center, origin, cell, shape, cells, lookup, packed, out,
           missed):
    """``out[i]``: sum_k c_k min(exit_k, D) at sample i through the grid, each direction made by ``frame_axis``
    and each tap placed as ``grid._tap_marks`` placed it (so every tap finds the cell built for it);
    ``missed[i]`` where one did not."""
    last = t[len(t) - 1]
    for i in prange(points.shape[0]):
        total = 0.0
        for k in range(axes.shape[0]):
            wx, wy, wz = frame_axis(normals[i, 0], normals[i, 1], normals[i, 2], axes[k, 0], axes[k, 1], axes[k, 2])
            reach = last
            t0, d0 = 0.0, 0.0
            for j in range(len(t)):
                h = t[j]
                if h + gap < t0 - d0:  # certainly inside: no surface nearer the last read than |d0|
                    continue
                x = ((points[i, 0] + h * wx - center[0]) - origin[0]) / cell
                y = ((points[i, 1] + h * wy - center[1]) - origin[1]) / cell
                z = ((points[i, 2] + h * wz - center[2]) - origin[2]) / cell
                d = packed_at(x, y, z, shape, cells, lookup, packed)
                if np.isnan(d):
                    missed[i] = True
                    break
                if d >= 0.0:
                    reach = _reach(t0, d0, h, d, lean[k], gap)
                    break
                t0, d0 = h, d
            total += weights[k] * min(reach, last)
        out[i] = total
