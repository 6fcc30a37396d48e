"""Reading a sparse grid (``grid.SdfGrid``'s arrays): the trilinear value at grid-unit points, NaN where no cell
was built; one point in a kernel (``trilinear_at``: calcAO's, the cones' and field thickness's), many at once
(``_trilinear``), and numpy's path for few (``_trilinear_numpy``: the same bits)."""

from __future__ import annotations

import numpy as np

from aobake.core.jit import njit, prange


@njit(cache=True, parallel=True)
def _trilinear(local, shape, cells, lookup, corners, values, out):
    """Trilinear SDF at grid-unit points into ``out``; NaN where a point has no built cell.

    (A flag set inside prange would not be seen after it: the NaN is the report.)
    """
    for p in prange(len(local)):
        out[p] = trilinear_at(local[p, 0], local[p, 1], local[p, 2], shape, cells, lookup, corners, values)


def _trilinear_numpy(local, shape, cells, lookup, corners, values, out):
    """``_trilinear`` for small inputs: the same arithmetic, operation for operation (the same bits)."""
    f = np.floor(local)
    with np.errstate(invalid="ignore"):
        ijk = f.astype(np.int64)
    nx, ny, nz = shape
    inside = ((ijk >= 0).all(axis=1) & (ijk[:, 0] < nx - 1) & (ijk[:, 1] < ny - 1) & (ijk[:, 2] < nz - 1)
              & np.isfinite(local).all(axis=1))
    out[:] = np.nan
    at = np.flatnonzero(inside)
    key = ijk[at, 0] + nx * (ijk[at, 1] + ny * ijk[at, 2])
    if len(lookup):
        row = lookup[key].astype(np.int64)
    else:
        row = np.searchsorted(cells, key)
        found = row < len(cells)
        found[found] = cells[row[found]] == key[found]
        row[~found] = -1
    at, row = at[row >= 0], row[row >= 0]
    t = local[at] - f[at]
    tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
    v = values[corners[row]]
    x00 = v[:, 0] * (1 - tx) + v[:, 1] * tx
    x10 = v[:, 2] * (1 - tx) + v[:, 3] * tx
    x01 = v[:, 4] * (1 - tx) + v[:, 5] * tx
    x11 = v[:, 6] * (1 - tx) + v[:, 7] * tx
    out[at] = (x00 * (1 - ty) + x10 * ty) * (1 - tz) + (x01 * (1 - ty) + x11 * ty) * tz


@njit(cache=True, inline="always")
def trilinear_at(x, y, z, shape, cells, lookup, corners, values):
    """The trilinear SDF at one grid-unit point (``SdfGrid``'s arrays; ``lookup`` empty: binary search
    of ``cells``); NaN where the point has no built cell.  Also calcAO's fused kernel (ao.py) reads it."""
    row, tx, ty, tz = cell_at(x, y, z, shape, cells, lookup)
    if row < 0:
        return np.nan
    c = corners[row]
    return blend(values[c[0]], values[c[1]], values[c[2]], values[c[3]], values[c[4]], values[c[5]], values[c[6]],
                 values[c[7]], tx, ty, tz)


@njit(cache=True, inline="always")
def packed_at(x, y, z, shape, cells, lookup, packed):
    """``trilinear_at`` where each cell's corner values lie together, ``packed`` (C, 8) = values[corners]: one
    read of a cache line for eight scattered ones (field thickness's kernel: 0.33 -> 0.19 CPU seconds on
    spot's 1024^2 map).  The same arithmetic: the same bits."""
    row, tx, ty, tz = cell_at(x, y, z, shape, cells, lookup)
    if row < 0:
        return np.nan
    v = packed[row]
    return blend(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], tx, ty, tz)


@njit(cache=True, inline="always")
def cell_at(x, y, z, shape, cells, lookup):
    """(the row in ``cells`` of the cell holding grid-unit point (x, y, z), -1 where none was built; the
    point's place in it, tx, ty, tz in [0, 1))."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    fx, fy, fz = np.floor(x), np.floor(y), np.floor(z)
    i, j, k = int(fx), int(fy), int(fz)
    if i < 0 or j < 0 or k < 0 or i >= nx - 1 or j >= ny - 1 or k >= nz - 1:
        return -1, 0.0, 0.0, 0.0
    key = i + nx * (j + ny * k)
    if len(lookup):
        row = lookup[key]
    else:
        row = np.searchsorted(cells, key)
        if row >= len(cells) or cells[row] != key:
            row = -1
    return row, x - fx, y - fy, z - fz


@njit(cache=True, inline="always")
def blend(v0, v1, v2, v3, v4, v5, v6, v7, tx, ty, tz):
    """The trilinear blend of a cell's corner values (``grid.CORNERS``' order) at (tx, ty, tz)."""
    x00 = v0 * (1 - tx) + v1 * tx
    x10 = v2 * (1 - tx) + v3 * tx
    x01 = v4 * (1 - tx) + v5 * tx
    x11 = v6 * (1 - tx) + v7 * tx
    return (x00 * (1 - ty) + x10 * ty) * (1 - tz) + (x01 * (1 - ty) + x11 * ty) * tz
