"""Stage 3, sdf: the signed distance field calcAO reads, exact or as a sparse grid.

Sign convention: negative inside.  The sign comes from the generalized
winding number (libigl's fast winding number): a point is inside where
|w| > 1/2.  That stays right on open meshes, triangle soups, overlapping parts
and inside-out shells (|w| ignores orientation), where ray parity and
pseudo-normal signs break.  Distances are exact double precision point-mesh
distances (libigl AABB tree).

``ExactSdf`` answers any point exactly: the reference.  ``SdfGrid`` holds exact
values only at the nodes of the cells that samples fall in (the band argument
of design-notes.md: every tap lies within R of its surface, so nothing else is
ever read) and interpolates trilinearly.  Coordinates are shifted to the
scene's centre first, so far-from-origin assets keep their precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

# The 8 corners of a cell, as (i, j, k) offsets, in trilinear weight order.
CORNERS = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], np.int64)
CHUNK = 1 << 20  # points per libigl call: bounds temporary memory (~100 MB)


class ExactSdf:
    """The exact signed distance to a triangle mesh, callable on (N, 3) world points."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.center = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
        self.vertices = np.ascontiguousarray(vertices - self.center, np.float64)
        self.faces = np.ascontiguousarray(faces, np.int64)
        self.queries = 0
        # Built once: rebuilding the tree per call cost ~1.3 s on 1.1M triangles.
        self.tree = igl.AABB()
        self.tree.init(self.vertices, self.faces)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.local(np.asarray(points, np.float64) - self.center)

    def local(self, points: np.ndarray) -> np.ndarray:
        """Signed distance at points already shifted by ``-center``."""
        out = np.empty(len(points))
        for start in range(0, len(points), CHUNK):
            q = np.ascontiguousarray(points[start:start + CHUNK])
            d2, _, _ = self.tree.squared_distance(self.vertices, self.faces, q)
            w = igl.fast_winding_number(self.vertices, self.faces, q)
            out[start:start + CHUNK] = np.sqrt(np.maximum(d2, 0.0)) * np.where(np.abs(w) > 0.5, -1.0, 1.0)
        self.queries += len(points)
        return out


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
    """

    center: np.ndarray
    origin: np.ndarray
    cell: float
    shape: tuple[int, int, int]
    cells: np.ndarray
    corners: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        for arr in (self.center, self.origin, self.cells, self.corners, self.values):
            arr.setflags(write=False)

    @property
    def computed(self) -> int:
        """How many node values were computed."""
        return len(self.values)

    @property
    def dense(self) -> int:
        """How many nodes a dense grid over the same box would hold."""
        return int(np.prod(np.asarray(self.shape, np.int64)))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        local = (np.asarray(points, np.float64) - self.center - self.origin) / self.cell
        ijk = np.floor(local).astype(np.int64)
        if np.any(ijk < 0) or np.any(ijk >= np.asarray(self.shape) - 1):
            raise ValueError("SdfGrid queried outside its box")
        frac = local - ijk
        keys = _cell_keys(ijk, self.shape)
        slot = np.searchsorted(self.cells, keys)
        slot = np.minimum(slot, len(self.cells) - 1)
        if np.any(self.cells[slot] != keys):
            raise ValueError("SdfGrid queried outside the cells it was built for")
        corner_values = self.values[self.corners[slot]]  # (N, 8)
        fx, fy, fz = frac[:, 0:1], frac[:, 1:2], frac[:, 2:3]
        wx = np.hstack([1 - fx, fx])
        wy = np.hstack([1 - fy, fy])
        wz = np.hstack([1 - fz, fz])
        weights = (wx[:, None, None, :] * wy[:, None, :, None] * wz[:, :, None, None]).reshape(-1, 8)
        return np.einsum("ij,ij->i", weights, corner_values)


def build_grid(exact: ExactSdf, points: np.ndarray, cell: float) -> SdfGrid:
    """A grid holding exact values at the corners of every cell that one of ``points`` falls in."""
    local = np.asarray(points, np.float64).reshape(-1, 3) - exact.center
    origin = np.floor(local.min(axis=0) / cell) * cell - cell
    ijk = np.floor((local - origin) / cell).astype(np.int64)
    shape = tuple(int(v) for v in ijk.max(axis=0) + 3)
    cells = np.unique(_cell_keys(ijk, shape))
    cell_ijk = np.stack(np.unravel_index(cells, shape, order="F"), axis=1)
    node_ijk = (cell_ijk[:, None, :] + CORNERS[None, :, :]).reshape(-1, 3)
    nodes, corners = np.unique(_cell_keys(node_ijk, shape), return_inverse=True)
    node_pos = np.stack(np.unravel_index(nodes, shape, order="F"), axis=1) * cell + origin
    values = exact.local(node_pos)
    return SdfGrid(center=exact.center.copy(), origin=origin, cell=float(cell), shape=shape,
                   cells=cells, corners=corners.reshape(-1, 8).astype(np.int64), values=values)


def _cell_keys(ijk: np.ndarray, shape) -> np.ndarray:
    nx, ny, _ = shape
    return ijk[:, 0] + nx * (ijk[:, 1] + ny * ijk[:, 2])
