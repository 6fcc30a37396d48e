"""The field that field thickness reads (``thickness_field``): the AO's own grid where it holds the nodes of the
inward taps, and cells of their own for the rest, built only when a thickness map is asked for.

The AO's grid holds the field where the estimator's taps land, outside the surface; thickness reads it inside,
along directions about -n up to the thickness distance D (``geometry.taps.thickness_pattern``).  Those taps
are fixed in advance, as the AO's are, so the grid is built for exactly the cells they fall in
(``grid.build_grid``), laid on the AO grid's lattice: a node the AO grid computed (round the surface, and
outside it where a direction has left the solid) is taken from it, and only the others are computed.  Their
values are exact up to one tap spacing plus two cells (``limit``): the reads that bracket an exit, which lie
at most a spacing apart across the surface, are within that of it; farther values are clamped, which only
loosens a bracket's lower bound.

Where the AO's field is no grid, the thickness field is what it would be: the exact SDF at the taps (method
"exact", the reference), or, for a small bake whose AO reads the exact SDF at its taps (method "auto"), the
grid or the exact taps, whichever costs less (``build_grid``'s ``taps_if_fewer``).
"""

from __future__ import annotations

import numpy as np

from aobake.fields.exact import ExactSdf
from aobake.fields.grid import SdfGrid, _check_grid_memory, build_grid
from aobake.fields.tapfield import TapField
from aobake.geometry.taps import thickness_pattern


def thickness_field(exact: ExactSdf, field, points: np.ndarray, normals: np.ndarray, distance: float,
                    radius: float, cell_ratio: float, directions: int, steps: int):
    """The field thickness reads at ``points`` (N, 3) about unit outward ``normals``: its taps' grid over the
    AO ``field``'s lattice and values (an ``SdfGrid``), the exact SDF (the AO reads it: method "exact"), or,
    beside a ``TapField``, a grid or the exact taps."""
    grid = getattr(field, "main", field)  # (a GridPair's main grid: the turned normals' extra cells are few)
    if not isinstance(grid, (SdfGrid, TapField)):
        return exact
    pattern = thickness_pattern(normals, distance, directions, steps)
    cell = grid.cell if isinstance(grid, SdfGrid) else cell_ratio * radius
    _check_grid_memory(points, distance, directions * steps, cell / distance)
    return build_grid(exact, points, pattern, pattern.heights, cell, taps_if_fewer=isinstance(grid, TapField),
                      limit=distance / steps + 2 * cell, known=grid if isinstance(grid, SdfGrid) else None)


def slack(field, distance: float) -> float:
    """How far a pair of reads may break the bracket of an exit before it is taken for an opening (the sign
    changed where no surface is): half a cell of a grid (its interpolation errs by a fraction of one near
    creases; a quarter cell, the thin-wall check's margin, read a few false openings on a sphere), a hair
    of D where the field is exact."""
    return 0.5 * float(field.cell) if isinstance(field, SdfGrid) else 1e-9 * distance
