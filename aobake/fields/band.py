"""The grid's node values (``band_values``): exact near surfaces; far from every surface, at the odd nodes
of a dense mesh's grid, the (bi/tri)linear interpolation of the exact values at the even nodes around them.

A node's exact distance costs a closest-point search whose work grows with the distance over the triangles'
size (the boxes a search must open lie within a cap of radius ~ sqrt(2 d s) round the foot point): on the
1.6M-triangle scan (edges 1/75 of R), the nodes beyond R/3 cost 5.0 of the band's 5.5 CPU seconds.  Far from
every surface the distance is smooth, except where two sheets are equally near (the medial surface, where
it folds), so there the exact values at the even nodes (all indices even: a lattice of twice the cell)
carry it.  An odd node takes the mean of its even neighbours (the midpoint interpolation along its odd
axes, as the winding numbers of ``signs.grid_signs`` do) where they are all at least ``FAR_CELLS`` cells
from any surface and their closest points (to a triangle's size) lie within ``SPREAD_CELLS`` cells of each
other (one smooth sheet, not a fold between two); every other node is searched.  The error of such a node is that of a
grid of two cells over a smooth distance at >= 4.3 cells from its sheet: 3 (2c)^2 / (8d) < c/3 round an
edge, far less on a face (tests/test_band.py bounds it per node).  On the study set, with the rule forced
on every mesh, calcAO's per-vertex error against the exact SDF moves from 0.45 to 0.45 / 255 on
stanford-bunny.obj (mean; p99 2.86 -> 2.83), 0.35 -> 0.37 on igea, 0.87 -> 0.94 on ogre: the grid's own
error (docs/how-it-works.md, "The band").  No surface lies between such nodes, so their sign is their
neighbours'.

Only where the mesh is dense against the cell (``dense_mesh``: at least ``DENSE_TRIANGLES`` triangles in a
cell's area, on the mean) and the grid large (``MIN_NODES``): there the far searches are what the band
costs.  Measured (in process, warm trees, the grid's build): the 1.1M bunny's vertex bake (85 triangles a
cell) 8.75 -> 3.84 s, the 1.6M scan's 2048^2 pair (116) 7.7 -> 2.9 CPU seconds of searches; igea (269k,
19 a cell) 4.0 against 3.95 s, where the near searches cost as much as the far ones: it, and every game
mesh (a fraction of a triangle a cell), keeps every node exact.  The searches must give
closest points (fcpw's); the CUDA backend's, which give distances alone, keep every node exact.
"""

from __future__ import annotations

import numpy as np

from aobake.core.budget import DENSE_LIMIT
from aobake.core.jit import njit, prange
from aobake.fields.exact import ExactSdf
from aobake.fields.signs import _mark_sign_nodes, grid_signs

FAR_CELLS = 6.0        # an odd node is interpolated where all its even neighbours are this many cells from surfaces
SPREAD_CELLS = 4.0     # and their closest points lie within this many cells of each other (one smooth sheet)
DENSE_TRIANGLES = 40.0  # a dense mesh: this many triangles (or more) in a cell's area, on the mean
SURVEYED = 65536       # triangles, evenly spread, whose mean area ``dense_mesh`` takes (not 17.8M cross products)
MIN_NODES = 65536      # grids of fewer nodes are computed exactly (the interpolation's bookkeeping would not pay)


def dense_mesh(exact: ExactSdf, cell: float) -> bool:
    """Whether ``exact``'s triangles are small against ``cell``: ``DENSE_TRIANGLES`` or more in a cell's area."""
    if not len(exact.faces):
        return False
    v, f = exact.vertices, exact.faces[::max(1, len(exact.faces) // SURVEYED)]  # (the mean of a spread sample)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    return area > 0 and len(f) * cell * cell / area >= DENSE_TRIANGLES


def band_values(exact: ExactSdf, ijk: np.ndarray, origin: np.ndarray, cell: float, limit: float) -> np.ndarray:
    """Signed distances at grid nodes ``ijk`` (N, 3) (node (0, 0, 0) at local ``origin``): exact where under
    ``limit`` and +-``limit`` beyond, except far odd nodes of a dense mesh's grid, interpolated (above)."""
    ijk = np.ascontiguousarray(ijk, np.int64)
    span = (ijk.max(axis=0) + 3).astype(np.int64) if len(ijk) else np.zeros(3, np.int64)
    odd = (ijk & 1).astype(bool).any(axis=1)
    if (len(ijk) < MIN_NODES or not odd.any() or float(np.prod(span.astype(np.float64))) > DENSE_LIMIT
            or not dense_mesh(exact, cell)):
        return _exact_values(exact, ijk, origin, cell, limit)
    mark = np.zeros(int(np.prod(span)), np.bool_)
    _mark_sign_nodes(ijk, odd, span, mark)  # the even nodes: the grid's own and those odd nodes read
    even = np.flatnonzero(mark)
    del mark
    slot = np.full(int(np.prod(span)), -1, np.int32)
    slot[even] = np.arange(len(even), dtype=np.int32)
    even_ijk = np.stack(np.unravel_index(even, tuple(span), order="F"), axis=1)
    # a little past the limit, so that what is interpolated near it is not bent by the clamp
    reach = limit + 2 * cell
    found = exact.closest_band(even_ijk * cell + origin, reach)
    if found is None:  # (a search without closest points: every node exact)
        return _exact_values(exact, ijk, origin, cell, limit)
    even_distance, face = found
    # where each even node's closest point lies, to a triangle's size: its closest triangle's centroid (a
    # dense mesh's triangles are a quarter cell and less, against the ``SPREAD_CELLS`` cells compared)
    foot = np.full((len(even), 3), np.nan)
    hit = face >= 0
    foot[hit] = exact.vertices[exact.faces[face[hit]]].mean(axis=1)
    mean, least, spread = np.empty(len(ijk)), np.empty(len(ijk)), np.empty(len(ijk))
    _stencil(ijk, odd, span, slot, even_distance, foot, mean, least, spread)
    far = odd & (least >= FAR_CELLS * cell) & (spread <= SPREAD_CELLS * cell)
    near = np.flatnonzero(~far & odd)
    distance = np.empty(len(ijk))
    distance[near] = exact.unsigned_band(ijk[near] * cell + origin, limit, ordered=True)
    # signs at every node computed: the even ones (with those outside the grid) and the near odd ones
    both = np.concatenate([even_ijk, ijk[near]])
    sign = grid_signs(exact, both, np.concatenate([even_distance, distance[near]]), origin, cell)
    signed_even = even_distance * sign[:len(even)]
    values = np.empty(len(ijk))
    values[near] = np.minimum(distance[near], limit) * sign[len(even):]
    own = np.flatnonzero(~odd)
    values[own] = np.clip(signed_even[slot[_keys(ijk[own], span)]], -limit, limit)
    _stencil(ijk, far, span, slot, signed_even, foot, mean, least, spread)  # (no surface between them: one sign)
    values[far] = np.clip(mean[far], -limit, limit)
    return values


def _exact_values(exact: ExactSdf, ijk: np.ndarray, origin: np.ndarray, cell: float, limit: float) -> np.ndarray:
    distance = exact.unsigned_band(ijk * cell + origin, limit, ordered=True)  # (nodes in key order)
    return distance * grid_signs(exact, ijk, distance, origin, cell)


def _keys(ijk: np.ndarray, span: np.ndarray) -> np.ndarray:
    return ijk[:, 0] + span[0] * (ijk[:, 1] + span[1] * ijk[:, 2])


@njit(cache=True, parallel=True)
def _stencil(ijk, which, span, slot, values, foot, mean, least, spread):
    """For each node ``which`` marks, over the even nodes around it (its odd axes' two neighbours each, as
    ``signs._interpolate_winding`` reads them): the mean and the least magnitude of ``values``, and the
    largest distance between two of their closest points ``foot`` (NaN rows: none within reach, skipped);
    other rows are left as they are."""
    rows = np.empty(8, np.int64)
    for n in prange(len(ijk)):
        if not which[n]:
            continue
        i, j, k = ijk[n, 0], ijk[n, 1], ijk[n, 2]
        total = 0.0
        low = np.inf
        count = 0
        for c in range(8):
            di, dj, dk = c & 1, (c >> 1) & 1, (c >> 2) & 1
            if (di and not i & 1) or (dj and not j & 1) or (dk and not k & 1):
                continue
            row = slot[(i & ~1) + 2 * di + span[0] * ((j & ~1) + 2 * dj + span[1] * ((k & ~1) + 2 * dk))]
            total += values[row]
            low = min(low, abs(values[row]))
            count += 1
        mean[n] = total / count
        least[n] = low
        far = 0.0
        for a in range(8):  # (the corners again: the rows of this node's stencil, pairwise)
            da, db, dc = a & 1, (a >> 1) & 1, (a >> 2) & 1
            if (da and not i & 1) or (db and not j & 1) or (dc and not k & 1):
                continue
            ra = slot[(i & ~1) + 2 * da + span[0] * ((j & ~1) + 2 * db + span[1] * ((k & ~1) + 2 * dc))]
            for b in range(a + 1, 8):
                ea, eb, ec = b & 1, (b >> 1) & 1, (b >> 2) & 1
                if (ea and not i & 1) or (eb and not j & 1) or (ec and not k & 1):
                    continue
                rb = slot[(i & ~1) + 2 * ea + span[0] * ((j & ~1) + 2 * eb + span[1] * ((k & ~1) + 2 * ec))]
                d2 = 0.0
                for axis in range(3):
                    d2 += (foot[ra, axis] - foot[rb, axis]) ** 2
                if d2 == d2:  # (NaN: a node with no surface within reach)
                    far = max(far, np.sqrt(d2))
        spread[n] = far
