"""Signs of a grid's nodes: the winding number, computed at about a third of them and interpolated at
the rest (``grid_signs``)."""

from __future__ import annotations

import numpy as np

from aobake.core.budget import DENSE_LIMIT
from aobake.core.jit import njit, prange, use_kernel
from aobake.fields.exact import ExactSdf, inside_sign

NEAR_CELLS = 2.0    # grid nodes nearer a surface than this many cells get their own winding number (grid_signs)
INTERPOLATED_MARGIN = 0.3  # an interpolated |winding number| within this of 1/2 is computed (grid_signs)


def grid_signs(exact: ExactSdf, ijk: np.ndarray, distance: np.ndarray, origin: np.ndarray, cell: float) -> np.ndarray:
    """``exact.sign`` at grid nodes ``ijk`` (N, 3) (their unsigned ``distance``), with the winding number
    computed at about a third of them (truck 2048^2: 0.36 -> 0.2 s).

    Off the surface the winding number is harmonic, and smooth at the scale of a cell: a node with no
    surface within ``NEAR_CELLS`` cells (a ball that holds every node it is interpolated from, at most
    sqrt 3 cells away: no surface lies between them, where the winding number would jump) takes the
    (bi/tri)linear interpolation of the winding numbers at the even nodes (all indices even) around it,
    where the interpolated magnitude lies more than ``INTERPOLATED_MARGIN`` from 1/2.  The interpolation's
    own error is about 0.002 there (the truck's 220k such nodes; a linear fit's error near an open edge,
    the worst case, is ~ 1 / (64 pi) at two cells); the margin also covers the cheap expansion's error
    (``winding_number``).  Even nodes (also those not in the grid), near nodes and the nodes the margin sends
    back are computed.  Signs equal ``exact.sign``'s at every node of every asset: tests/test_sdf.py.
    A box of nodes over ``DENSE_LIMIT`` (its marks would not fit) is signed node by node.
    """
    if exact.winding is None or not len(ijk):
        return np.ones(len(ijk))
    span = (ijk.max(axis=0) + 2).astype(np.int64)  # a box one past the nodes (an odd node's upper even neighbour)
    if float(np.prod(span.astype(np.float64))) > DENSE_LIMIT:
        return exact.sign(ijk * cell + origin)
    ijk = np.ascontiguousarray(ijk, np.int64)
    free = (distance >= NEAR_CELLS * cell) & (ijk & 1).astype(bool).any(axis=1)
    mark = np.zeros(int(np.prod(span)), np.bool_)
    small = not use_kernel(len(ijk))  # (numpy's passes, the kernels' result: numba's start costs more here)
    (_mark_sign_nodes_numpy if small else _mark_sign_nodes)(ijk, free, span, mark)
    needed = np.flatnonzero(mark)
    del mark
    slot = np.full(int(np.prod(span)), -1, np.int32)
    slot[needed] = np.arange(len(needed), dtype=np.int32)
    computed = exact.winding_number(np.stack(np.unravel_index(needed, tuple(span), order="F"), axis=1) * cell + origin)
    w = np.empty(len(ijk))
    doubtful = np.empty(len(ijk), np.bool_)
    (_interpolate_winding_numpy if small else _interpolate_winding)(ijk, free, span, slot, computed,
                                                                    INTERPOLATED_MARGIN, w, doubtful)
    if doubtful.any():
        w[doubtful] = exact.winding_number(ijk[doubtful] * cell + origin)
    return inside_sign(w)


@njit(cache=True, parallel=True)
def _mark_sign_nodes(ijk, free, span, mark):
    """Mark the nodes whose winding number ``grid_signs`` computes: each node not ``free``, and the even
    nodes free ones interpolate from (parallel races only ever write True)."""
    for n in prange(len(ijk)):
        i, j, k = ijk[n, 0], ijk[n, 1], ijk[n, 2]
        if not free[n]:
            mark[i + span[0] * (j + span[1] * k)] = True
            continue
        for c in range(8):
            di, dj, dk = c & 1, (c >> 1) & 1, (c >> 2) & 1
            if (di and not i & 1) or (dj and not j & 1) or (dk and not k & 1):
                continue
            mark[(i & ~1) + 2 * di + span[0] * ((j & ~1) + 2 * dj + span[1] * ((k & ~1) + 2 * dk))] = True


@njit(cache=True, parallel=True)
def _interpolate_winding(ijk, free, span, slot, computed, margin, w, doubtful):
    """w: the computed winding number of a node not ``free``; a free node's mean over the even nodes
    around it (its odd axes' two neighbours: the (bi/tri)linear interpolation at their midpoint), and
    ``doubtful`` where that lies within ``margin`` of 1/2 in magnitude."""
    for n in prange(len(ijk)):
        i, j, k = ijk[n, 0], ijk[n, 1], ijk[n, 2]
        doubtful[n] = False
        if not free[n]:
            w[n] = computed[slot[i + span[0] * (j + span[1] * k)]]
            continue
        total = 0.0
        count = 0
        for c in range(8):
            di, dj, dk = c & 1, (c >> 1) & 1, (c >> 2) & 1
            if (di and not i & 1) or (dj and not j & 1) or (dk and not k & 1):
                continue
            total += computed[slot[(i & ~1) + 2 * di + span[0] * ((j & ~1) + 2 * dj + span[1] * ((k & ~1) + 2 * dk))]]
            count += 1
        w[n] = total / count
        doubtful[n] = abs(abs(w[n]) - 0.5) <= margin


def _even_neighbours(ijk: np.ndarray, span: np.ndarray):
    """For each of the 8 corner offsets c: (which nodes have it, their even neighbour's key): the numpy
    form of the kernels' inner loop, in the same order."""
    i, j, k = ijk[:, 0], ijk[:, 1], ijk[:, 2]
    for c in range(8):
        di, dj, dk = c & 1, (c >> 1) & 1, (c >> 2) & 1
        valid = np.ones(len(ijk), bool)
        for d, axis in ((di, i), (dj, j), (dk, k)):
            if d:
                valid &= (axis & 1).astype(bool)
        key = (i & ~1) + 2 * di + span[0] * ((j & ~1) + 2 * dj + span[1] * ((k & ~1) + 2 * dk))
        yield valid, key


def _mark_sign_nodes_numpy(ijk, free, span, mark):
    """``_mark_sign_nodes`` for small grids (the same marks)."""
    i, j, k = ijk[~free, 0], ijk[~free, 1], ijk[~free, 2]
    mark[i + span[0] * (j + span[1] * k)] = True
    for valid, key in _even_neighbours(ijk[free], span):
        mark[key[valid]] = True


def _interpolate_winding_numpy(ijk, free, span, slot, computed, margin, w, doubtful):
    """``_interpolate_winding`` for small grids (the same sums in the same order: the same bits)."""
    own = ~free
    i, j, k = ijk[own, 0], ijk[own, 1], ijk[own, 2]
    w[own] = computed[slot[i + span[0] * (j + span[1] * k)]]
    total = np.zeros(int(free.sum()))
    count = np.zeros(len(total))
    for valid, key in _even_neighbours(ijk[free], span):
        total[valid] += computed[slot[key[valid]]]
        count += valid
    w[free] = total / count
    doubtful[:] = False
    doubtful[free] = np.abs(np.abs(w[free]) - 0.5) <= margin
