"""The exact SDF read at calcAO's taps themselves: the field of small vertex bakes (method "auto")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.fields.exact import ExactSdf


@dataclass(frozen=True)
class TapField:
    """The exact SDF read at the taps themselves, for bakes with fewer taps than their grid would have
    nodes (method "auto": small vertex bakes): exact, and fewer values than a grid.  A tap lies within its
    height (at most ``reach``) of the surface point it starts from, so the search bounded by ``reach`` is
    exact for every tap.

    nodes: the nodes the grid would have computed; dense: those of its dense box.
    """

    exact: ExactSdf
    reach: float
    nodes: int
    dense: int

    exact_at_taps = True  # no cells to add for turned normals, no thin walls to check

    def counts(self) -> dict:
        """The report's figures of this field (the values computed so far)."""
        return dict(tap_field=True, grid_nodes_avoided=self.nodes, grid_nodes_dense=self.dense,
                    sdf_values_computed=int(self.exact.queries))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.exact.band(np.asarray(points, np.float64) - self.exact.center, self.reach)
