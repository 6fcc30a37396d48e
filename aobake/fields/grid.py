"""The sparse SDF grid: exact values at the corners of the cells calcAO's taps land in, read trilinearly.

``SdfGrid`` holds exact values (``ExactSdf``) only at the nodes of the cells that taps fall in (the band
argument of design-notes.md: every tap lies within R of its surface, so nothing else is ever read) and
interpolates trilinearly.  Its node values come from ``band.band_values`` (signs: ``signs.grid_signs``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core.budget import DENSE_LIMIT
from aobake.core.jit import njit, prange, use_kernel
from aobake.fields.exact import ExactSdf
from aobake.fields.band import band_values
from aobake.fields.tapfield import TapField
from aobake.fields.trilinear import _trilinear, _trilinear_numpy, trilinear_at  # noqa: F401  (trilinear_at: the kernels')
from aobake.geometry.bounds import row_bounds
from aobake.geometry.taps import TapPattern, probe_directions, tap_heights, tap_pattern

# What auto weighs: the cost of one exact tap against one grid node (its distance, its sign, its share of
# the grid's bookkeeping and reads).  ``benchmarks/components.py --auto`` measured the ratio on nine vertex
# bakes of the shared assets: median 1.07 (0.52 to 2.34); at 1.0 auto picks the faster field on 8 of the 9
# (the alligator's grid costs 0.22 s against its taps' 0.12 s).
TAP_COST = 1.0
THIN_CHECK_SAMPLES = 4096  # samples whose taps a grid's thin-wall check reads exactly (``thin_wall_share``)
CLEAR_CELLS = 2.5  # a tap the grid reads farther than this from a surface has none in its cell (thin_wall_share)

# The 8 corners of a cell, as (i, j, k) offsets, in trilinear weight order.
CORNERS = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], np.int64)


@dataclass(frozen=True)
class SdfGrid:
    """A sparse regular grid of exact SDF values, read by trilinear interpolation.

    center:   (3,) world point subtracted from every query (precision).
    origin:   (3,) local position of node (0, 0, 0).
    cell:     cell edge length, world units.
    shape:    (3,) nodes per axis of the (virtual) dense grid.
    cells:    (C,) int64 sorted keys of the cells that hold samples.
    corners:  (C, 8) int64 index into ``values`` of each cell's corner nodes.
    values:   (M,) float64 SDF at the M computed nodes.
    lookup:   dense int32 map from cell key to its row in ``cells`` (-1: none),
              when the dense grid is small enough (``DENSE_LIMIT``); else None
              and cells are found by binary search.
    """

    center: np.ndarray
    origin: np.ndarray
    cell: float
    shape: tuple[int, int, int]
    cells: np.ndarray
    corners: np.ndarray
    values: np.ndarray
    lookup: np.ndarray | None = None

    def __post_init__(self) -> None:
        for arr in (self.center, self.origin, self.cells, self.corners, self.values):
            arr.setflags(write=False)

    exact_at_taps = False  # interpolated: turned normals need cells of their own, thin walls are checked

    @property
    def computed(self) -> int:
        """How many node values were computed."""
        return len(self.values)

    def counts(self) -> dict:
        """The report's figures of this field."""
        return dict(grid_nodes_computed=self.computed, grid_nodes_dense=self.dense, grid_cell=self.cell,
                    grid_shape=list(self.shape), sdf_values_computed=self.computed)

    def extended(self, exact: ExactSdf, points: np.ndarray, normals: np.ndarray, radius: float,
                 settings) -> "GridPair":
        """This grid and one over the taps of ``points`` along ``normals`` (turned after this one was built)."""
        return GridPair(self, grid_field(exact, points, normals, radius, settings))

    @property
    def dense(self) -> int:
        """How many nodes a dense grid over the same box would hold."""
        return int(np.prod(np.asarray(self.shape, np.int64)))

    def read(self, points: np.ndarray) -> np.ndarray:
        """Trilinear values at ``points``; NaN where no cell was built (values are never NaN)."""
        local = np.ascontiguousarray((np.asarray(points, np.float64) - self.center - self.origin) / self.cell)
        out = np.empty(len(local))
        lookup = self.lookup if self.lookup is not None else np.zeros(0, np.int32)
        read = _trilinear if use_kernel(len(local)) else _trilinear_numpy  # (numba's start costs more below)
        read(local, np.asarray(self.shape, np.int64), self.cells, lookup, self.corners, self.values, out)
        return out

    def __call__(self, points: np.ndarray) -> np.ndarray:
        out = self.read(points)
        missed = np.isnan(out)
        if missed.any():
            local = (np.asarray(points, np.float64)[missed] - self.center - self.origin) / self.cell
            ijk = np.floor(local)
            if (ijk < 0).any() or (ijk >= np.asarray(self.shape) - 1).any():
                raise ValueError("SdfGrid queried outside its box")
            raise ValueError("SdfGrid queried outside the cells it was built for")
        return out


@dataclass(frozen=True)
class GridPair:
    """Two grids read as one: ``main``, and ``extra`` for the cells only it holds (the taps of samples whose
    normals were turned after ``main`` was built)."""

    main: SdfGrid
    extra: SdfGrid

    exact_at_taps = False
    counts = SdfGrid.counts

    @property
    def cell(self) -> float:
        return self.main.cell

    @property
    def computed(self) -> int:
        return self.main.computed + self.extra.computed

    @property
    def dense(self) -> int:
        return self.main.dense

    @property
    def shape(self):
        return self.main.shape

    def __call__(self, points: np.ndarray) -> np.ndarray:
        out = self.main.read(points)
        missed = np.isnan(out)
        if missed.any():
            out[missed] = self.extra(np.asarray(points)[missed])
        return out

    def read(self, points: np.ndarray) -> np.ndarray:
        """Trilinear values at ``points``; NaN where neither grid built a cell (as ``SdfGrid.read``)."""
        out = self.main.read(points)
        missed = np.isnan(out)
        if missed.any():
            out[missed] = self.extra.read(np.asarray(points)[missed])
        return out


def build_grid(exact: ExactSdf, points: np.ndarray, normals, heights: np.ndarray,
               cell: float, taps_if_fewer: bool = False, *, limit: float | None = None,
               known: "SdfGrid | None" = None) -> "SdfGrid | TapField":
    """A grid holding exact values at the corners of every cell a tap p + h d falls in.

    ``points`` are (N, 3); ``normals`` the directions d: (N, 3), (P, N, 3) or a ``TapPattern`` (P sets
    of N, made one at a time); ``heights`` the K tap distances.  The N x P x K taps are never stored, only
    the keys of their cells.  ``taps_if_fewer``: a ``TapField`` instead where the taps cost no more than
    the grid's nodes and its thin-wall check's exact reads (``TAP_COST``; the check reads as many values as
    the taps themselves on a small bake: the alligator's sheet, 16k taps, 12k nodes).

    ``limit``: node values are exact under it and clamped beyond (default the taps' reach plus two cells:
    every value a tap reads).  ``known``: a grid of the same ``cell`` whose node values are taken where a
    node of this one coincides with one of its nodes (this grid's nodes are laid on its lattice), so only
    the others are computed (field thickness over the AO's grid: ``fields.thickness``).
    """
    points = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    count, direction = _direction_sets(normals)
    heights = np.ascontiguousarray(heights, np.float64).ravel()
    reach = float(np.abs(heights).max()) if len(heights) else 0.0
    lo, hi = row_bounds(points) - exact.center + [[-reach], [reach]]
    origin = np.floor(lo / cell) * cell - cell
    if known is not None:  # on its lattice: node (i, j, k) here is node (i, j, k) + shift there
        origin = known.origin + np.floor((lo - cell - known.origin) / cell) * cell
    shape = tuple(int(v) for v in np.floor((hi - origin) / cell).astype(np.int64) + 3)
    dense = int(np.prod(np.asarray(shape, np.int64)))
    taps = len(points) * len(heights) * count
    offsets = _cell_keys(CORNERS, shape)  # corner node keys relative to the cell key
    lookup = None
    if dense <= DENSE_LIMIT:  # the taps' cells marked as they are found: no (N x K) keys array
        mark = np.zeros(dense, bool)
        for k in range(count):
            _mark_cells_of_taps(points, np.ascontiguousarray(direction(k), np.float64), heights, exact.center, origin, float(cell), shape, mark)
        cells = np.flatnonzero(mark)
        del mark
        node_mark = np.zeros(dense, bool)
        node_keys = cells[:, None] + offsets[None, :]
        node_mark[node_keys] = True
        nodes = np.flatnonzero(node_mark)
        slot = np.full(dense, -1, np.int32)
        slot[nodes] = np.arange(len(nodes), dtype=np.int32)
        corners = slot[node_keys].astype(np.int64)
        lookup = np.full(dense, -1, np.int32)
        lookup[cells] = np.arange(len(cells), dtype=np.int32)
    else:
        keys = np.concatenate([_cells_of_taps(points, np.ascontiguousarray(direction(k), np.float64), heights,
                                              exact.center, origin, float(cell), shape) for k in range(count)])
        keys.sort()  # (not np.unique: a hash table in numpy 2.4, 100x slower than a sort)
        cells = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        nodes, corners = np.unique((cells[:, None] + offsets[None, :]).ravel(), return_inverse=True)
        corners = corners.reshape(-1, 8).astype(np.int64)
    checked = min(len(points), THIN_CHECK_SAMPLES) * len(heights)
    if taps_if_fewer and taps * TAP_COST <= len(nodes) + checked:
        return TapField(exact, reach, len(nodes), dense)
    ijk = np.stack(np.unravel_index(nodes, shape, order="F"), axis=1)
    # A node of a tap's cell is within the tap's height plus a cell diagonal of the surface it started on.
    limit = reach + 2 * cell if limit is None else limit
    if known is None:
        values = band_values(exact, ijk, origin, cell, limit)
    else:
        values = known_values(known, ijk + np.rint((origin - known.origin) / cell).astype(np.int64))
        fresh = np.isnan(values)
        values[fresh] = band_values(exact, ijk[fresh], origin, cell, limit) if fresh.any() else 0.0
    return SdfGrid(center=exact.center.copy(), origin=origin, cell=float(cell), shape=shape,
                   cells=cells, corners=corners, values=values, lookup=lookup)


def known_values(grid: SdfGrid, ijk: np.ndarray) -> np.ndarray:
    """``grid``'s node values at nodes ``ijk`` (N, 3) of its lattice; NaN where it computed none."""
    out = np.full(len(ijk), np.nan)
    shape = np.asarray(grid.shape, np.int64)
    inside = np.flatnonzero(((ijk >= 0) & (ijk < shape)).all(axis=1))
    keys = _cell_keys(ijk[inside], shape)  # (a node's key ravels as a cell's)
    own = (grid.cells[:, None] + _cell_keys(CORNERS, grid.shape)[None, :]).ravel()
    if grid.dense <= DENSE_LIMIT:  # a dense map from node key to value slot
        slot = np.full(grid.dense, -1, np.int64)
        slot[own] = grid.corners.ravel()
        found = slot[keys]
    else:
        order = np.argsort(own, kind="stable")
        own, slots = own[order], grid.corners.ravel()[order]
        at = np.minimum(np.searchsorted(own, keys), len(own) - 1)
        found = np.where(own[at] == keys, slots[at], -1)
    out[inside[found >= 0]] = grid.values[found[found >= 0]]
    return out


def sample_grid(exact: ExactSdf, points: np.ndarray, normals: np.ndarray, radius: float, taps: int = 5,
                probes: int = 1, cell_ratio: float = 1 / 12, taps_if_fewer: bool = False) -> "SdfGrid | TapField":
    """The grid for calcAO at ``points`` along ``normals``: every tap of every probe lands in a built cell
    (``taps_if_fewer``: see ``build_grid``)."""
    dirs = probe_directions(normals, probes)[0] if probes > 1 else normals[None]
    return pattern_grid(exact, points, dirs, tap_heights(radius, taps), radius, cell_ratio, taps_if_fewer)


def pattern_grid(exact: ExactSdf, points: np.ndarray, directions, heights: np.ndarray, radius: float,
                 cell_ratio: float, taps_if_fewer: bool = False) -> "SdfGrid | TapField":
    """The grid over the taps points + heights[j] * direction k (``build_grid``'s ``normals``)."""
    _check_grid_memory(points, radius, _direction_sets(directions)[0] * len(heights), cell_ratio)
    return build_grid(exact, points, directions, heights, cell_ratio * radius, taps_if_fewer)


def grid_field(exact: ExactSdf, points: np.ndarray, normals: np.ndarray, radius: float, settings,
               taps_if_fewer: bool = False) -> "SdfGrid | TapField":
    """The field "grid" (registry.FIELDS): a sparse grid over the taps (``tap_pattern``: the estimator's)
    of ``points`` along ``normals``."""
    pattern = tap_pattern(normals, radius, settings)
    return pattern_grid(exact, points, pattern, pattern.heights, radius, settings.cell_ratio, taps_if_fewer)


def _direction_sets(directions):
    """(P, k -> (N, 3) directions) of an (N, 3) or (P, N, 3) array or a ``TapPattern``."""
    if isinstance(directions, TapPattern):
        return directions.count, directions.direction
    directions = np.asarray(directions, np.float64)
    if directions.ndim == 2:
        directions = directions[None]
    return len(directions), lambda k: np.ascontiguousarray(directions[k])


def auto_field(exact: ExactSdf, points: np.ndarray, normals: np.ndarray, radius: float,
               settings) -> "SdfGrid | TapField":
    """The field "auto": the grid, or the exact SDF at the taps where they are fewer than its nodes."""
    return grid_field(exact, points, normals, radius, settings, taps_if_fewer=True)


def thin_wall_share(exact: ExactSdf, grid: "SdfGrid | GridPair", points: np.ndarray, normals: np.ndarray,
                    heights: np.ndarray, limit: int = THIN_CHECK_SAMPLES) -> float:
    """The share of (up to ``limit`` samples') taps where the grid reads the wrong side of a surface by
    more than a quarter cell: walls thinner than a cell, whose inside the grid can't hold (near a
    crease the grid may also flip a sign, but only by a hair).

    Only taps whose side is certain count (``ExactSdf.clear_sign``): a thin wall's inside has a winding
    number near 1 and its outside near 0, while a tap whose winding number is near 1/2 (beside an open
    shell's rim) is on no side a thin wall could hide; computing those at full accuracy cost ADIS16480.STL's
    vertex bake 0.55 of this check's 0.85 s.

    Only taps the grid reads within ``CLEAR_CELLS`` cells of a surface are searched: where a surface
    crosses a tap's cell, each of its corners lies within the cell's diagonal of it (sqrt 3 cells, a third
    more where ``band`` interpolated a far corner), and so does their trilinear mean; a tap read farther
    has no surface in its cell, which lies all on its corners' side, whose signs are exact.  On the 1.6M
    scan's 2048^2 pair the far taps' searches were 0.46 s of 0.53."""
    if not len(points):
        return 0.0
    pick = np.linspace(0, len(points) - 1, min(len(points), limit)).astype(np.int64)
    taps = (points[pick][None] + heights[:, None, None] * normals[pick][None]).reshape(-1, 3)
    g = grid(taps)
    local = taps - exact.center
    sign, certain = exact.clear_sign(local)
    near = np.flatnonzero(~(np.abs(g) > CLEAR_CELLS * grid.cell))  # (and NaN: no cell of the grid's)
    e = exact.unsigned_band(local[near], float(np.abs(heights).max()) + 2 * grid.cell) * sign[near]
    wrong = (np.sign(g[near]) != np.sign(e)) & (np.abs(g[near] - e) > grid.cell / 4) & certain[near]
    return float(wrong.sum() / max(1, certain.sum()))


def _check_grid_memory(points: np.ndarray, radius: float, taps_per_point: int, cell_ratio: float) -> None:
    """Refuse (``ResourceError``) a grid whose tap keys and dense index would not fit in memory."""
    from aobake.core import budget

    cell = cell_ratio * radius
    extent = np.ptp(row_bounds(points), axis=0) + 2 * radius if len(points) else np.zeros(3)
    dense = float(np.prod(np.floor(extent / cell) + 4))
    taps = float(len(points)) * taps_per_point
    needed = taps * budget.BYTES_PER_TAP + (dense * budget.BYTES_PER_DENSE_NODE if dense <= DENSE_LIMIT else 0)
    factor = budget.fits_factor(needed)
    budget.require(needed, f"the SDF grid ({taps:,.0f} taps, cell {cell:.3g})",
                   f"use fewer samples (a smaller --texture) or --cell-ratio {min(1.0, cell_ratio * factor):.3g}")


def _cell_keys(ijk: np.ndarray, shape) -> np.ndarray:
    nx, ny, _ = shape
    return ijk[:, 0] + nx * (ijk[:, 1] + ny * ijk[:, 2])


def _cells_of_taps(points, normals, heights, center, origin, cell, shape) -> np.ndarray:
    """The cell key of every tap points[p] + heights[k] * normals[p] (taps p-major): numpy's where
    ``use_kernel`` says no, else the kernel's (the same arithmetic, the same keys)."""
    if not use_kernel(len(points) * len(heights)):
        tap = points[:, None, :] + heights[None, :, None] * normals[:, None, :]
        c = np.floor(((tap - center) - origin) / cell).astype(np.int64)
        return (c[..., 0] + shape[0] * (c[..., 1] + shape[1] * c[..., 2])).ravel()
    keys = np.empty(len(points) * len(heights), np.int64)
    _tap_keys(points, normals, heights, center, origin, cell, np.asarray(shape, np.int64), keys)
    return keys


def _mark_cells_of_taps(points, normals, heights, center, origin, cell, shape, mark) -> None:
    """mark[key] = True at the cell key of every tap (``_cells_of_taps``'s keys), without storing them."""
    if not use_kernel(len(points) * len(heights)):
        mark[_cells_of_taps(points, normals, heights, center, origin, cell, shape)] = True
    else:
        _tap_marks(points, normals, heights, center, origin, cell, np.asarray(shape, np.int64), mark)


@njit(cache=True, parallel=True)
def _tap_keys(points, normals, heights, center, origin, cell, shape, keys):
    """The cell key of every tap points[p] + heights[k] * normals[p] (taps p-major)."""
    m = len(heights)
    for p in prange(len(points)):
        for k in range(m):
            keys[p * m + k] = _tap_key(points, normals, heights, center, origin, cell, shape, p, k)


@njit(cache=True, parallel=True)
def _tap_marks(points, normals, heights, center, origin, cell, shape, mark):
    """mark[key] = True at the cell of every tap (parallel races only ever write True)."""
    for p in prange(len(points)):
        for k in range(len(heights)):
            mark[_tap_key(points, normals, heights, center, origin, cell, shape, p, k)] = True


@njit(cache=True, inline="always")
def _tap_key(points, normals, heights, center, origin, cell, shape, p, k):
    """The cell key of tap points[p] + heights[k] * normals[p].

    The arithmetic is the query's, operation for operation (``SdfGrid.__call__``:
    tap, minus centre, minus origin, over cell), so a tap on a cell boundary is
    marked in the very cell its query will read.
    """
    i = int(np.floor(((points[p, 0] + heights[k] * normals[p, 0] - center[0]) - origin[0]) / cell))
    j = int(np.floor(((points[p, 1] + heights[k] * normals[p, 1] - center[1]) - origin[1]) / cell))
    n = int(np.floor(((points[p, 2] + heights[k] * normals[p, 2] - center[2]) - origin[2]) / cell))
    return i + shape[0] * (j + shape[1] * n)
