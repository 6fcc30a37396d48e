"""Bounds of large point arrays, in one compiled pass."""

from __future__ import annotations

import numpy as np

from aobake.core.jit import njit, prange, use_kernel


def row_bounds(points: np.ndarray) -> np.ndarray:
    """(2, C) min and max of each column of ``points`` (N, C), N > 0, as numpy's min and max give them.

    From ``SMALL`` float64 (N, 3) rows on, one compiled pass over the rows in parallel blocks (the truck
    2048^2 bake's 2.2M texel points: 30 -> 5 ms), numpy's for a column holding a NaN or an infinity; under
    it one strided numpy pass per column, 4x faster than ``min(axis=0)`` on millions of rows.
    """
    if use_kernel(len(points)) and points.dtype == np.float64 and points.ndim == 2 and points.shape[1] == 3:
        blocks = np.empty((BOUNDS_BLOCKS, 3, 3))
        _bounds_kernel(points, blocks)
        out = np.stack([blocks[:, 0].min(axis=0), blocks[:, 1].max(axis=0)])
        for k in np.flatnonzero(~np.isfinite(blocks[:, 2].sum(axis=0))):  # a column holding NaN or an infinity
            out[:, k] = points[:, k].min(), points[:, k].max()
        return out
    return np.array([[points[:, k].min() for k in range(points.shape[1])],
                     [points[:, k].max() for k in range(points.shape[1])]])


BOUNDS_BLOCKS = 64


@njit(cache=True, parallel=True)
def _bounds_kernel(points, blocks):
    """Over block ``b`` of the (N, 3) rows: each column's min (``blocks[b, 0]``), max (``blocks[b, 1]``) and
    sum of 0 * value (``blocks[b, 2]``: NaN once a NaN or an infinity is met, else 0)."""
    n = len(points)
    step = (n + len(blocks) - 1) // len(blocks)
    for b in prange(len(blocks)):
        x0 = y0 = z0 = np.inf
        x1 = y1 = z1 = -np.inf
        xs = ys = zs = 0.0
        for i in range(b * step, min(n, (b + 1) * step)):
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            x0, x1, xs = min(x0, x), max(x1, x), xs + 0.0 * x
            y0, y1, ys = min(y0, y), max(y1, y), ys + 0.0 * y
            z0, z1, zs = min(z0, z), max(z1, z), zs + 0.0 * z
        blocks[b, 0, 0], blocks[b, 0, 1], blocks[b, 0, 2] = x0, y0, z0
        blocks[b, 1, 0], blocks[b, 1, 1], blocks[b, 1, 2] = x1, y1, z1
        blocks[b, 2, 0], blocks[b, 2, 1], blocks[b, 2, 2] = xs, ys, zs
