"""Rasterise UV triangles: which texel (sub-)samples lie in, or near, which triangle.

Texel space: x to the right, y down the image (glTF's v), one unit per texel,
texel (i, j) spans [i, i+1) x [j, j+1) and its centre is (i + 0.5, j + 0.5).
With ``supersample`` N, sample (a, b) of the N x N grid sits at
((a + 0.5) / N, (b + 0.5) / N) in texel units.

A compiled kernel (numba, parallel over triangles) walks each triangle's
bounding box twice: once to count the samples it keeps, once to write them.
``reach`` > 0 keeps samples outside a triangle but within that many texels of
it (conservative coverage), with barycentrics of the nearest point on the
triangle, so thin and tiny triangles still get samples and chart edges read
the surface at the edge itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core.jit import njit, prange, row_bands

CONSERVATIVE_REACH = 0.5 * np.sqrt(2.0)  # half a texel's diagonal: every texel a triangle touches
MIN_UV_AREA = 1e-12  # twice the texel-space area below which a UV triangle has no interior
STRICT = 1e-9  # barycentrics a strictly inside sample exceeds (``strict``: an edge's samples are outside)


@dataclass(frozen=True)
class Hits:
    """Samples near triangles.

    tri:    (M,) int64 triangle index (non-decreasing: each triangle's hits in a run).
    sample: (M,) int64 flat sample index, y * (W * N) + x on the N-times-finer grid.
    dist:   (M,) float64 distance in texels from the sample to the triangle (0 inside).

    A hit's barycentrics (of the sample, or of its nearest point on the triangle) are not stored:
    ``hit_barycentrics`` recomputes them, with the same arithmetic, for the hits that are used.
    """

    tri: np.ndarray
    sample: np.ndarray
    dist: np.ndarray


def rasterize(tri: np.ndarray, width: int, height: int, supersample: int = 1, reach: float = 0.0,
              strict: bool = False) -> Hits:
    """Samples of a ``width`` x ``height`` texel grid within ``reach`` texels of triangles ``tri`` (T, 3, 2).

    Triangles whose texel-space area is zero are skipped (they cover nothing).
    ``strict`` (with reach 0): samples exactly on an edge count as outside, so
    triangles that only share an edge never both claim a sample.
    """
    tri = np.ascontiguousarray(tri, np.float64)
    n = int(supersample)
    size = np.array([width * n, height * n])
    k0, span = _sample_ranges(tri, width, height, n, reach)
    covered = np.zeros(0, np.bool_)
    if reach > 0:  # a sample inside some triangle takes no near-miss from another (it would lose to the hit)
        covered = np.zeros(int(size[0]) * int(size[1]), np.bool_)
        _raster_pass(tri, k0, span, n, 0.0, False, int(width * n), np.zeros(0, np.bool_), covered,
                     np.zeros(len(tri), np.int64), False, *_NO_OUTPUT)
    args = (tri, k0, span, n, float(reach), bool(strict), int(width * n), covered, np.zeros(0, np.bool_))
    counts = np.zeros(len(tri), np.int64)
    _raster_pass(*args, counts, False, *_NO_OUTPUT)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    total = int(offsets[-1])
    out = (np.empty(total, np.int64), np.empty(total, np.int64), np.empty(total))
    _raster_pass(*args, offsets, True, *out)
    return Hits(*out)


def _sample_ranges(tri: np.ndarray, width: int, height: int, n: int, reach: float):
    """(k0, span) (T, 2): the first sample index and the count per axis whose centres lie in each
    triangle's bounding box grown by ``reach``."""
    lo = np.nanmin(tri, axis=1) - reach
    hi = np.nanmax(tri, axis=1) + reach
    # Sample index range per axis: (k + 0.5) / n in [lo, hi]  <=>  k in [lo n - 0.5, hi n - 0.5].
    size = np.array([width * n, height * n])
    with np.errstate(invalid="ignore"):
        k0 = np.clip(np.nan_to_num(np.ceil(lo * n - 0.5), nan=0), 0, size).astype(np.int64)
        k1 = np.clip(np.nan_to_num(np.floor(hi * n - 0.5), nan=-1), -1, size - 1).astype(np.int64)
    return k0, np.maximum(k1 - k0 + 1, 0)


_NO_OUTPUT = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))


@njit(cache=True, parallel=True)
def _raster_pass(tri, k0, span, n, reach, strict, row, covered, mark, counts, fill, out_tri, out_sample, out_dist):
    """Count (``fill`` False: into ``counts``) or write (``counts`` = offsets) the kept samples per triangle.
    ``covered`` (empty: none): samples inside some triangle, which take no near-miss hits.
    ``mark`` (empty: none): set True at every kept sample (parallel races only ever write True)."""
    eps = STRICT if strict else 0.0
    for t in prange(len(tri)):
        ax, ay, e0x, e0y, e1x, e1y, den = _edges(tri, t)
        if not (abs(den) > MIN_UV_AREA):
            continue
        at = counts[t] if fill else 0
        kept = 0
        for j in range(span[t, 1]):
            ky = k0[t, 1] + j
            py = (ky + 0.5) / n - ay
            for i in range(span[t, 0]):
                kx = k0[t, 0] + i
                px = (kx + 0.5) / n - ax
                l0, l1, l2 = _barycentric(px, py, e0x, e0y, e1x, e1y, den)
                dist = 0.0
                if l0 > eps and l1 > eps and l2 > eps or (not strict and l0 >= 0 and l1 >= 0 and l2 >= 0):
                    pass
                elif reach > 0:
                    if len(covered) and covered[ky * row + kx]:
                        continue
                    dist = _nearest_edge(px, py, e0x, e0y, e1x, e1y)[0]
                    if dist > reach:
                        continue
                else:
                    continue
                if len(mark):
                    mark[ky * row + kx] = True
                if fill:
                    out_tri[at + kept] = t
                    out_sample[at + kept] = ky * row + kx
                    out_dist[at + kept] = dist
                kept += 1
        if not fill:
            counts[t] = kept


@njit(cache=True, parallel=True)
def _count_pass(tri, k0, span, row, bands, counts):
    """counts[sample] += 1 for every triangle whose interior holds the sample (``_raster_pass``'s strict
    test), parallel over ``bands`` of sample rows (``jit.row_bands``: the increments would race across
    triangles, not across rows)."""
    for b in prange(len(bands) - 1):
        y0, y1 = bands[b] // row, bands[b + 1] // row
        for t in range(len(tri)):
            lo, hi = max(k0[t, 1], y0), min(k0[t, 1] + span[t, 1], y1)
            if lo < hi:
                _count_rows(tri, t, k0, span, row, lo, hi, counts)


@njit(cache=True, inline="always")
def _count_rows(tri, t, k0, span, row, lo, hi, counts):
    """``_count_pass`` for triangle ``t`` over sample rows [lo, hi)."""
    ax, ay, e0x, e0y, e1x, e1y, den = _edges(tri, t)
    if abs(den) > MIN_UV_AREA:
        for ky in range(lo, hi):
            py = ky + 0.5 - ay
            for i in range(span[t, 0]):
                kx = k0[t, 0] + i
                l0, l1, l2 = _barycentric(kx + 0.5 - ax, py, e0x, e0y, e1x, e1y, den)
                if l0 > STRICT and l1 > STRICT and l2 > STRICT:
                    counts[ky * row + kx] += 1


@njit(cache=True, inline="always")
def hit_barycentrics(tri, t, kx, ky, n):
    """(b0, b1, b2) of a non-strict hit of triangle ``t`` at sample (kx, ky) (``n`` a texel): the sample's
    own inside the triangle, else those of its nearest point on it, as ``_raster_pass`` found them."""
    ax, ay, e0x, e0y, e1x, e1y, den = _edges(tri, t)
    px, py = (kx + 0.5) / n - ax, (ky + 0.5) / n - ay
    l0, l1, l2 = _barycentric(px, py, e0x, e0y, e1x, e1y, den)
    if l0 >= 0 and l1 >= 0 and l2 >= 0:
        return l0, l1, l2
    _, b0, b1, b2 = _nearest_edge(px, py, e0x, e0y, e1x, e1y)
    return b0, b1, b2


@njit(cache=True, inline="always")
def _edges(tri, t):
    """Triangle ``t``'s first corner (ax, ay), its edges e0, e1 from it, and twice its signed area."""
    ax, ay = tri[t, 0, 0], tri[t, 0, 1]
    e0x, e0y = tri[t, 1, 0] - ax, tri[t, 1, 1] - ay
    e1x, e1y = tri[t, 2, 0] - ax, tri[t, 2, 1] - ay
    return ax, ay, e0x, e0y, e1x, e1y, e0x * e1y - e0y * e1x


@njit(cache=True, inline="always")
def _barycentric(px, py, e0x, e0y, e1x, e1y, den):
    """(l0, l1, l2) of the point (px, py) relative to a triangle's first corner, edges e0, e1."""
    l1 = (px * e1y - py * e1x) / den
    l2 = (e0x * py - e0y * px) / den
    return 1.0 - l1 - l2, l1, l2


@njit(cache=True, inline="always")
def _nearest_edge(px, py, e0x, e0y, e1x, e1y):
    """(distance, barycentrics) of the point of triangle (0, e0, e1) nearest to (px, py)."""
    best, b0, b1, b2 = np.inf, 0.0, 0.0, 0.0
    for edge in range(3):
        if edge == 0:
            sx, sy, dx, dy = 0.0, 0.0, e0x, e0y
        elif edge == 1:
            sx, sy, dx, dy = e0x, e0y, e1x - e0x, e1y - e0y
        else:
            sx, sy, dx, dy = e1x, e1y, -e1x, -e1y
        rx, ry = px - sx, py - sy
        length2 = max(dx * dx + dy * dy, 1e-300)
        u = min(max((rx * dx + ry * dy) / length2, 0.0), 1.0)
        gx, gy = rx - u * dx, ry - u * dy
        gap = np.sqrt(gx * gx + gy * gy)
        if gap < best:
            best = gap
            if edge == 0:
                b0, b1, b2 = 1.0 - u, u, 0.0
            elif edge == 1:
                b0, b1, b2 = 0.0, 1.0 - u, u
            else:
                b0, b1, b2 = u, 0.0, 1.0 - u
    return best, b0, b1, b2


def coverage_counts(tri: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width) int32: how many triangles contain each texel centre (strictly inside): ``rasterize``'s
    strict samples, counted as they are found (no hits stored)."""
    tri = np.ascontiguousarray(tri, np.float64)
    k0, span = _sample_ranges(tri, width, height, 1, 0.0)
    counts = np.zeros(width * height, np.int32)
    _count_pass(tri, k0, span, width, row_bands(height, width), counts)
    return counts.reshape(height, width)
