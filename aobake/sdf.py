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

import threading
from dataclasses import dataclass
from dataclasses import field as dataclass_field

import igl
import numpy as np

from .jit import SMALL, njit, prange
from .load import row_bounds

# The 8 corners of a cell, as (i, j, k) offsets, in trilinear weight order.
CORNERS = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], np.int64)
CHUNK = 1 << 20  # points per libigl call: bounds temporary memory (~100 MB)
FAR = 1e30       # the distance where there is no occluder at all (finite, so 0 * FAR stays 0)
SIGN_MARGIN = 0.25  # |winding number| within this of 1/2 is re-evaluated (the cheap expansion's error < 0.24)
NEAR_CELLS = 2.0    # grid nodes nearer a surface than this many cells get their own winding number (grid_signs)
INTERPOLATED_MARGIN = 0.3  # an interpolated |winding number| within this of 1/2 is computed (grid_signs)


class ExactSdf:
    """The exact signed distance to a triangle mesh, callable on (N, 3) world points."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, solid_faces: np.ndarray | None = None,
                 band: bool = False):
        """Distances to ``faces``; the sign from the winding number of ``solid_faces`` (default: ``faces``).

        ``band``: ``band`` will be called, so its closest-point tree is built now, in a thread beside the
        winding number's (the two builds overlap: 1.1M faces 1.65 -> 1.4 s)."""
        self.center = row_bounds(vertices).mean(axis=0) if len(vertices) else np.zeros(3)
        self.vertices = np.ascontiguousarray(vertices - self.center, np.float64)
        self.faces = np.ascontiguousarray(faces, np.int64)
        self.solid = self.faces if solid_faces is None else np.ascontiguousarray(solid_faces, np.int64)
        self.queries = 0
        # Trees are built once (rebuilding per call cost ~1.3 s on 1.1M triangles), and only when used: a
        # grid bake reads distances through ``band`` alone, and never builds libigl's AABB tree (1.1 s).
        self._tree = self.winding = self._fcpw = None
        building = None
        if band and len(self.faces):
            building = threading.Thread(target=self._closest_points, daemon=True)
            building.start()
        if len(self.solid):  # the winding number's tree, also built once
            self.winding = igl.FastWindingNumberBVH()
            self.winding.init(self.vertices, self.solid)
        if building is not None:
            building.join()

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.local(np.asarray(points, np.float64) - self.center)

    def band(self, points: np.ndarray, limit: float, ordered: bool = False) -> np.ndarray:
        """Signed distance at points already shifted by ``-center``, exact where it is under ``limit`` and
        +-``limit`` beyond: what a grid over calcAO's taps needs (a tap reads no value above its height).
        The distance is ``unsigned_band``'s, the sign the winding number's, as in ``local``."""
        points = np.asarray(points, np.float64)
        return self.unsigned_band(points, limit, ordered) * self.sign(points)

    def unsigned_band(self, points: np.ndarray, limit: float, ordered: bool = False) -> np.ndarray:
        """The distance at points already shifted by ``-center``, exact under ``limit``, ``limit`` beyond.

        The closest-point search is bounded by ``limit`` (fcpw, float32 on the centred coordinates, about
        1.4x faster per query than libigl's unbounded AABB search, benchmarks/components.py).  Without fcpw
        it is ``local``'s distance, clamped.  Points not ``ordered`` (near ones next to each other, as a
        grid's nodes are) are searched in the order of coarse cells of ``limit`` / 4: neighbours share tree
        paths (taps of the bunny's vertices: 2x faster).
        """
        points = np.asarray(points, np.float64)
        scene = self._closest_points()
        if scene is not None and not ordered and len(points) > 1:
            cell = np.floor((points - points.min(axis=0)) / (limit / 4)).astype(np.int64)
            order = np.lexsort((cell[:, 2], cell[:, 1], cell[:, 0]))
            out = np.empty(len(points))
            out[order] = self.unsigned_band(points[order], limit, ordered=True)
            return out
        self.queries += len(points)
        if scene is not None:
            import fcpw
        out = np.full(len(points), limit)
        for start in range(0, len(points) if len(self.faces) else 0, CHUNK):
            q = points[start:start + CHUNK]
            if scene is None:
                d = self._distance(q)
            else:
                hits = fcpw.interaction_3D_list()
                scene.find_closest_points(np.asfortranarray(q, np.float32),
                                          np.full(len(q), limit * limit, np.float32), hits)
                d = np.fromiter((h.d for h in hits), np.float64, len(q))
            out[start:start + CHUNK] = np.minimum(np.where(np.isfinite(d), d, limit), limit)
        return out

    def tree(self):
        """libigl's AABB tree of the faces, built on first use."""
        if self._tree is None:
            self._tree = igl.AABB()
            self._tree.init(self.vertices, self.faces)
        return self._tree

    def sign(self, points: np.ndarray) -> np.ndarray:
        """-1 inside (|winding number| > 1/2), +1 outside, at local points."""
        return inside_sign(self.winding_number(points))

    def winding_number(self, points: np.ndarray) -> np.ndarray:
        """The generalized winding number of the solid at local points (0 everywhere without one).

        The fast winding number's cheaper expansion (accuracy 1: 4x faster on the truck's large
        triangles; its error there under 0.24) is re-evaluated at libigl's default accuracy wherever its
        magnitude falls within ``SIGN_MARGIN`` of the 1/2 threshold, so only values that could flip the
        sign pay the full cost.
        """
        if self.winding is None:
            return np.zeros(len(points))
        q = np.ascontiguousarray(points, np.float64)
        w = self.winding.winding_number(q, 1.0)
        near = np.abs(np.abs(w) - 0.5) < SIGN_MARGIN
        if near.any():
            w[near] = self.winding.winding_number(np.ascontiguousarray(q[near]), 2.0)
        return w

    def _closest_points(self):
        """fcpw's closest-point scene of the faces, built on first use; None without fcpw or faces."""
        if self._fcpw is None and len(self.faces):
            try:
                import fcpw
            except ImportError:
                return None
            scene = fcpw.scene_3D()
            scene.set_object_count(1)
            scene.set_object_vertices(np.asarray(self.vertices, np.float32), 0)
            scene.set_object_triangles(np.asarray(self.faces, np.int32), 0)
            scene.build(fcpw.aggregate_type.bvh_surface_area, True)
            self._fcpw = scene
        return self._fcpw

    def local(self, points: np.ndarray) -> np.ndarray:
        """Signed distance at points already shifted by ``-center``."""
        out = np.full(len(points), FAR)
        if not len(self.faces):  # nothing occludes (every part alpha-blended)
            self.queries += len(points)
            return out
        for start in range(0, len(points), CHUNK):
            q = np.ascontiguousarray(points[start:start + CHUNK])
            out[start:start + CHUNK] = self._distance(q) * self.sign(q)
        self.queries += len(points)
        return out

    def _distance(self, points: np.ndarray) -> np.ndarray:
        """The exact unbounded distance at (at most ``CHUNK``) local points: libigl's AABB tree."""
        q = np.ascontiguousarray(points, np.float64)
        d2, _, _ = self.tree().squared_distance(self.vertices, self.faces, q)
        return np.sqrt(np.maximum(d2, 0.0))


def inside_sign(w: np.ndarray) -> np.ndarray:
    """-1 where |winding number| > 1/2 (inside), +1 elsewhere."""
    return np.where(np.abs(w) > 0.5, -1.0, 1.0)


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

    @property
    def computed(self) -> int:
        """How many node values were computed."""
        return len(self.values)

    @property
    def dense(self) -> int:
        """How many nodes a dense grid over the same box would hold."""
        return int(np.prod(np.asarray(self.shape, np.int64)))

    def read(self, points: np.ndarray) -> np.ndarray:
        """Trilinear values at ``points``; NaN where no cell was built (values are never NaN)."""
        local = np.ascontiguousarray((np.asarray(points, np.float64) - self.center - self.origin) / self.cell)
        out = np.empty(len(local))
        lookup = self.lookup if self.lookup is not None else np.zeros(0, np.int32)
        _trilinear(local, np.asarray(self.shape, np.int64), self.cells, lookup, self.corners, self.values, out)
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


DENSE_LIMIT = 1 << 27  # nodes of the virtual dense grid up to which cells are marked in dense arrays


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

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.exact.band(np.asarray(points, np.float64) - self.exact.center, self.reach)


def build_grid(exact: ExactSdf, points: np.ndarray, normals: np.ndarray, heights: np.ndarray,
               cell: float, taps_if_fewer: bool = False) -> "SdfGrid | TapField":
    """A grid holding exact values at the corners of every cell a tap p + h n falls in.

    ``points`` and ``normals`` are (N, 3), ``heights`` the K tap distances; the
    N x K taps are never stored, only the keys of their cells.  ``taps_if_fewer``:
    a ``TapField`` instead where the N x K taps are no more than the grid's nodes.
    """
    points = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    normals = np.ascontiguousarray(normals, np.float64).reshape(-1, 3)
    heights = np.ascontiguousarray(heights, np.float64).ravel()
    reach = float(np.abs(heights).max()) if len(heights) else 0.0
    lo, hi = row_bounds(points) - exact.center + [[-reach], [reach]]
    origin = np.floor(lo / cell) * cell - cell
    shape = tuple(int(v) for v in np.floor((hi - origin) / cell).astype(np.int64) + 3)
    dense = int(np.prod(np.asarray(shape, np.int64)))
    taps = len(points) * len(heights)
    offsets = _cell_keys(CORNERS, shape)  # corner node keys relative to the cell key
    lookup = None
    if dense <= DENSE_LIMIT:  # the taps' cells marked as they are found: no (N x K) keys array
        mark = np.zeros(dense, bool)
        _mark_cells_of_taps(points, normals, heights, exact.center, origin, float(cell), shape, mark)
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
        keys = _cells_of_taps(points, normals, heights, exact.center, origin, float(cell), shape)
        keys.sort()  # (not np.unique: a hash table in numpy 2.4, 100x slower than a sort)
        cells = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        nodes, corners = np.unique((cells[:, None] + offsets[None, :]).ravel(), return_inverse=True)
        corners = corners.reshape(-1, 8).astype(np.int64)
    if taps_if_fewer and taps <= len(nodes):
        return TapField(exact, reach, len(nodes), dense)
    ijk = np.stack(np.unravel_index(nodes, shape, order="F"), axis=1)
    node_pos = ijk * cell + origin
    # A node of a tap's cell is within the tap's height plus a cell diagonal of the surface it started on.
    distance = exact.unsigned_band(node_pos, reach + 2 * cell, ordered=True)  # (nodes in key order)
    values = distance * grid_signs(exact, ijk, distance, origin, cell)
    return SdfGrid(center=exact.center.copy(), origin=origin, cell=float(cell), shape=shape,
                   cells=cells, corners=corners, values=values, lookup=lookup)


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
    _mark_sign_nodes(ijk, free, span, mark)
    needed = np.flatnonzero(mark)
    del mark
    slot = np.full(int(np.prod(span)), -1, np.int32)
    slot[needed] = np.arange(len(needed), dtype=np.int32)
    computed = exact.winding_number(np.stack(np.unravel_index(needed, tuple(span), order="F"), axis=1) * cell + origin)
    w = np.empty(len(ijk))
    doubtful = np.empty(len(ijk), np.bool_)
    _interpolate_winding(ijk, free, span, slot, computed, INTERPOLATED_MARGIN, w, doubtful)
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


def _cells_of_taps(points, normals, heights, center, origin, cell, shape) -> np.ndarray:
    """The cell key of every tap points[p] + heights[k] * normals[p] (taps p-major): numpy's for fewer
    than ``SMALL`` taps, else the kernel's (the same arithmetic, the same keys)."""
    if len(points) * len(heights) < SMALL:
        tap = points[:, None, :] + heights[None, :, None] * normals[:, None, :]
        c = np.floor(((tap - center) - origin) / cell).astype(np.int64)
        return (c[..., 0] + shape[0] * (c[..., 1] + shape[1] * c[..., 2])).ravel()
    keys = np.empty(len(points) * len(heights), np.int64)
    _tap_keys(points, normals, heights, center, origin, cell, np.asarray(shape, np.int64), keys)
    return keys


def _mark_cells_of_taps(points, normals, heights, center, origin, cell, shape, mark) -> None:
    """mark[key] = True at the cell key of every tap (``_cells_of_taps``'s keys), without storing them."""
    if len(points) * len(heights) < SMALL:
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


THIN_WALL_WARNING = 0.01  # share of checked taps on the wrong side of a thin wall that earns a warning


@dataclass(frozen=True)
class Occlusion:
    """What occludes, and the field calcAO reads (stage 3's output).

    occluders: (F, 3) faces that cast occlusion (alpha-blended ones dropped unless asked for).
    exact:     the exact SDF (None for method "raytrace").
    field:     what calcAO reads: ``exact``, or a sparse ``SdfGrid`` over it.
    rooms:     parts taken as rooms (inside-out shells around geometry).
    thin:      share of checked taps the grid reads on the wrong side of a thin wall.
    sheets:    parts that are open sheets: unsigned (they bound no inside).
    back:      (B,) int64 samples also evaluated from their back side (two-sided sheets).
    normals:   (N, 3) the probe normals calcAO follows (None: the samples' own).
    inverted:  inside-out solids (closed, empty, wound backwards): their samples probe outward.
    flipped:   samples whose normal pointed into a solid and was turned.
    """

    occluders: np.ndarray
    exact: "ExactSdf | None"
    field: object
    rooms: tuple[int, ...] = ()
    thin: float = 0.0
    sheets: tuple[int, ...] = ()
    back: np.ndarray = dataclass_field(default_factory=lambda: np.zeros(0, np.int64))
    normals: np.ndarray | None = None
    inverted: tuple[int, ...] = ()
    flipped: int = 0
    thin_taps: int = 0  # the bake's taps estimated to read the wrong side of a thin wall (thin x all taps)

    def counts(self) -> dict:
        out = {} if self.exact is None else {"exact_sdf_queries": int(self.exact.queries)}
        if isinstance(self.field, (SdfGrid, GridPair)):
            g = self.field
            out.update(grid_nodes_computed=g.computed, grid_nodes_dense=g.dense, grid_cell=g.cell,
                       grid_shape=list(g.shape), sdf_values_computed=g.computed)
        elif isinstance(self.field, TapField):
            out.update(tap_field=True, grid_nodes_avoided=self.field.nodes, grid_nodes_dense=self.field.dense,
                       sdf_values_computed=int(self.exact.queries))
        out.update(two_sided_samples=int(len(self.back)), normals_turned=int(self.flipped))
        return out

    def warnings(self, scene, settings) -> list[str]:
        out = [f"{scene.parts[i].name}: a closed shell wound inside-out (its normals point into it): taken as a "
               f"room, empty inside (--inverted solid keeps it solid)" for i in self.rooms]
        out += [f"{scene.parts[i].name}: a closed solid wound inside-out (its normals point into it): probed "
                f"outward" for i in self.inverted]
        if self.flipped:
            out.append(f"{self.flipped} vertex or texel normals pointed into a solid (inconsistent winding or "
                       f"flipped normals): probed outward")
        if self.thin > THIN_WALL_WARNING:
            out.append(f"about {self.thin_taps:,} taps ({100 * self.thin:.1f}% of those checked) read the wrong side "
                       f"of walls thinner than a grid cell (or of open sheets) ({self.field.cell:.3g}): --cell-ratio "
                       f"{settings.cell_ratio / 2:.3g}, --quality high or --method exact resolves them")
        return out


@dataclass(frozen=True)
class Shells:
    """How parts bound space (``classify_parts``): rooms (empty inside), inside-out solids (probed
    outward), open sheets (no inside: left out of the sign)."""

    rooms: tuple[int, ...] = ()
    inverted: tuple[int, ...] = ()
    sheets: tuple[int, ...] = ()


def classify_parts(scene, settings) -> Shells:
    rooms, solids = inside_out_shells(scene)
    if settings.inverted == "solid":
        rooms, solids = (), tuple(sorted(rooms + solids))
    sheets = sheet_parts(scene, scene.occluder_faces(settings.blend_occludes, exclude=rooms), settings.two_sided)
    return Shells(rooms, solids, sheets)


def exact_sdf(scene, settings, shells: Shells) -> ExactSdf:
    """The exact SDF of the occluders, signed by the winding number of all but rooms and sheets."""
    return ExactSdf(scene.vertices, scene.occluder_faces(settings.blend_occludes),
                    scene.occluder_faces(settings.blend_occludes, exclude=shells.rooms + shells.sheets),
                    band=settings.method in ("auto", "grid"))


def build_field(scene, samples, radius: float, settings, exact: "ExactSdf | None" = None) -> Occlusion:
    """The occluders of ``scene`` and the field for ``samples``: exact, or a sparse grid over the taps;
    with the probe normals (inside-out solids and inward vertex normals turned outward).

    ``exact``: reuse an exact SDF already built for the same scene and settings.
    """
    from .ao import tap_heights

    occluders = scene.occluder_faces(settings.blend_occludes)
    shells = classify_parts(scene, settings)
    back = two_sided_samples(scene, samples, shells.sheets, settings.two_sided)
    normals = samples.normals  # copied only where some are turned
    if shells.inverted and samples.part is not None:
        normals = _turned(normals, np.flatnonzero(np.isin(samples.part, shells.inverted)))
    common = dict(rooms=shells.rooms, sheets=shells.sheets, back=back, normals=normals, inverted=shells.inverted)
    if settings.method == "raytrace":
        return Occlusion(occluders, None, None, **common)
    exact = exact if exact is not None else exact_sdf(scene, settings, shells)
    if settings.method == "exact" or not samples.active.any():
        turned = turn_inward_normals(exact, exact, scene, samples, normals, radius, settings.taps)
        common.update(flipped=len(turned), normals=_turned(normals, turned))
        return Occlusion(occluders, exact, exact, **common)
    heights = tap_heights(radius, settings.taps)

    on = samples.active
    if on.all() and not len(back):  # (no copies of millions of rows)
        points, probe = samples.points, normals
    else:
        points = np.concatenate([samples.points[on], samples.points[back]])
        probe = np.concatenate([normals[on], -normals[back]])
    grid = sample_grid(exact, points, probe, radius, settings.taps, settings.probes, settings.cell_ratio,
                       taps_if_fewer=settings.method == "auto")
    turned = turn_inward_normals(grid, exact, scene, samples, normals, radius, settings.taps)
    if len(turned):
        aliased = probe is normals
        normals = _turned(normals, turned)
        probe = normals if aliased else probe
    common.update(flipped=len(turned), normals=normals)
    if isinstance(grid, TapField):  # exact at every tap: no cells to add for turned normals, no thin walls
        return Occlusion(occluders, exact, grid, **common)
    field = grid
    if len(turned):  # their taps get cells of their own
        field = GridPair(grid, sample_grid(exact, samples.points[turned], normals[turned], radius, settings.taps,
                                           settings.probes, settings.cell_ratio))
    thin = thin_wall_share(exact, field, points, probe, heights)
    common["thin_taps"] = int(round(thin * len(points) * len(heights)))
    return Occlusion(occluders, exact, field, thin=thin, **common)


def _turned(normals: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``normals`` with ``rows`` negated: a copy where there are any, else ``normals`` itself."""
    if not len(rows):
        return normals
    normals = normals.copy()
    normals[rows] *= -1
    return normals


def turn_inward_normals(field, exact: ExactSdf, scene, samples, normals: np.ndarray, radius: float,
                        taps: int) -> np.ndarray:
    """The samples whose probe normals (``normals``) point into a solid, to be turned.

    Only parts that show how it can happen are checked: inconsistent winding, or file normals that
    disagree with the winding.  There a sample is turned when its first tap lies inside by more than half
    the tap's height (read from ``field``: free) and the point as far behind it lies outside by as much
    (one exact query per suspect); a crease, a thin wall, a sheet or a part pushed into another never
    qualifies.
    """
    from .ao import tap_heights

    h = float(tap_heights(radius, taps)[0])
    on = np.flatnonzero(samples.active)
    if not len(on) or samples.part is None:
        return np.zeros(0, np.int64)
    present = np.flatnonzero(np.bincount(samples.part[on], minlength=len(scene.parts)))
    doubtful = [i for i in present if _doubtful_normals(scene, scene.parts[i])]  # (0.08 s on 1.1M faces)
    if not doubtful:
        return np.zeros(0, np.int64)
    on = on[np.isin(samples.part[on], doubtful)]
    first = np.asarray(field(samples.points[on] + h * normals[on]))
    suspects = on[np.nan_to_num(first, nan=0.0) < -0.5 * h]
    if not len(suspects):
        return np.zeros(0, np.int64)
    behind = samples.points[suspects] - h * normals[suspects] - exact.center
    return suspects[exact.band(behind, 2 * h) > 0.5 * h]


def _doubtful_normals(scene, part) -> bool:
    """The part's winding is inconsistent (an edge used twice in the same direction), or its file normals
    point against its winding at more than 1% of (up to 4096) faces."""
    faces = scene.part_faces(part)
    if not len(faces):
        return False
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = edges[:, 0] * np.int64(part.vertex_count) + edges[:, 1]
    keys.sort()  # (a sort: numpy 2.4's np.unique of ints is 100x slower here)
    if (keys[1:] == keys[:-1]).any():
        return True
    given = scene.normals[part.vertex_offset: part.vertex_offset + part.vertex_count]
    pick = np.linspace(0, len(faces) - 1, min(len(faces), 4096)).astype(np.int64)
    corner = given[faces[pick]].sum(axis=1)
    cross = scene.face_cross()[part.face_offset + pick]
    known = np.isfinite(corner).all(axis=1) & (np.linalg.norm(cross, axis=1) > 0)
    return bool(known.any() and ((corner[known] * cross[known]).sum(axis=1) < 0).mean() > 0.01)


def sheet_parts(scene, solid_faces: np.ndarray, two_sided: str = "auto") -> tuple[int, ...]:
    """Open sheets: parts where the scene's winding numbers just in front of and behind their faces sum to
    about 0 (-1/2 and +1/2), where a surface that bounds a solid, alone or with other parts (a truck body
    and its windows), gives 0 and 1.  A sheet bounds no inside, so it is left out of the sign.

    A scene of one part is tested only when it would be baked two-sided: leaving a lone sheet out of the
    sign changes nothing (its winding number stays under 1/2), and the test costs a winding-number tree
    of the whole mesh (1.2 s on 1.1M triangles).
    """
    if len(scene.parts) == 1 and not (two_sided == "on" or (two_sided == "auto" and scene.parts[0].double_sided)):
        return ()
    probes = [(i, _beside_faces(scene, part)) for i, part in enumerate(scene.parts)]
    probes = [(i, p) for i, p in probes if p is not None]
    if not probes or not len(solid_faces):
        return ()
    points = np.concatenate([np.concatenate(p) for _, p in probes])
    w = igl.fast_winding_number(np.ascontiguousarray(scene.vertices), np.ascontiguousarray(solid_faces),
                                np.ascontiguousarray(points))
    out, at = [], 0
    for i, (front, behind) in probes:
        n = len(front)
        if abs(np.median(w[at:at + n] + w[at + n:at + 2 * n])) < 0.5:
            out.append(i)
        at += 2 * n
    return tuple(out)


def two_sided_samples(scene, samples, sheets: tuple[int, ...], mode: str) -> np.ndarray:
    """The active samples on sheets seen from both sides: doubleSided ones ("auto"), all ("on"), none."""
    if mode == "off" or not sheets or samples.part is None:
        return np.zeros(0, np.int64)
    chosen = [i for i in sheets if mode == "on" or scene.parts[i].double_sided]
    return np.flatnonzero(np.isin(samples.part, chosen) & samples.active).astype(np.int64)


def _beside_faces(scene, part, probes: int = 512):
    """Points just in front of and just behind up to ``probes`` of the part's faces, 1e-4 of its size
    away: (front, behind), or None if it has no usable faces."""
    if part.face_count < 1:
        return None
    faces = scene.part_faces(part)
    pick = np.linspace(0, len(faces) - 1, min(len(faces), probes)).astype(np.int64)
    c = scene.face_cross()[part.face_offset + pick]
    length = np.linalg.norm(c, axis=1)
    good = length > 0
    if not good.any():
        return None
    verts = scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count]
    size = float(np.linalg.norm(np.ptp(verts[faces[pick[good]]].reshape(-1, 3), axis=0)))
    centroid = verts[faces[pick[good]]].mean(axis=1)
    step = (c[good] / length[good, None]) * (1e-4 * size)
    return centroid + step, centroid - step


def inside_out_shells(scene) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(rooms, solids): closed parts wound inside-out, around other geometry (rooms) or holding nothing
    (solids wound backwards, whose normals point into them).

    Inside-out: just in front of their faces, their own winding number is near -1.

    In front of a correctly wound closed part's faces (outside it) w = 0, and
    +1 behind them; an open sheet gives about +-1/2 or less; in front of an
    inverted shell's faces (inside it: backfacePicking.glb's cube, a room or
    sky box modelled from inside) w = -1.  Up to 512 faces per part are probed.
    Such a shell is a room only if other geometry lies inside it; an empty one
    is a solid wound backwards, and stays solid.
    """
    out, solids = [], []
    cross = scene.face_cross()
    for i, part in enumerate(scene.parts):
        if part.face_count < 4:  # a closed shell has 4 faces or more
            continue
        faces = scene.part_faces(part)
        verts = scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count]
        corner = verts[faces[:, 0]] - verts.mean(axis=0)
        if (corner * cross[part.face_offset: part.face_offset + part.face_count]).sum() >= 0:
            continue  # signed volume >= 0: not inside-out (and no winding-number tree to build)
        beside = _beside_faces(scene, part)
        if beside is None:
            continue
        verts = np.ascontiguousarray(scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count])
        faces = np.ascontiguousarray(scene.part_faces(part))
        w = igl.fast_winding_number(verts, faces, np.ascontiguousarray(beside[0]))
        if np.median(w) >= -0.8:  # an open sheet gives about -1/2 right in front of itself
            continue
        # A room holds something; an empty inside-out shell is a solid wound backwards (mode5's bolts).
        others = np.ones(len(scene.vertices), bool)
        others[part.vertex_offset: part.vertex_offset + part.vertex_count] = False
        others &= scene.used
        probe = scene.vertices[others]
        probe = probe[np.linspace(0, len(probe) - 1, min(len(probe), 4096)).astype(np.int64)] if len(probe) else probe
        if len(probe) and (np.abs(igl.fast_winding_number(np.ascontiguousarray(verts), np.ascontiguousarray(faces),
                                                          np.ascontiguousarray(probe))) > 0.5).any():
            out.append(i)
        else:
            solids.append(i)
    return tuple(out), tuple(solids)


def sample_grid(exact: ExactSdf, points: np.ndarray, normals: np.ndarray, radius: float, taps: int = 5,
                probes: int = 1, cell_ratio: float = 1 / 12, taps_if_fewer: bool = False) -> "SdfGrid | TapField":
    """The grid for calcAO at ``points`` along ``normals``: every tap of every probe lands in a built cell
    (``taps_if_fewer``: see ``build_grid``)."""
    from .ao import probe_directions, tap_heights

    dirs = probe_directions(normals, probes)[0] if probes > 1 else normals[None]
    _check_grid_memory(points, radius, len(dirs) * taps, cell_ratio)
    points = np.tile(points, (len(dirs), 1)) if len(dirs) > 1 else points
    return build_grid(exact, points, dirs.reshape(-1, 3), tap_heights(radius, taps),
                      cell_ratio * radius, taps_if_fewer)


def thin_wall_share(exact: ExactSdf, grid: "SdfGrid | GridPair", points: np.ndarray, normals: np.ndarray,
                    heights: np.ndarray, limit: int = 4096) -> float:
    """The share of (up to ``limit`` samples') taps where the grid reads the wrong side of a surface by
    more than a quarter cell: walls thinner than a cell, whose inside the grid can't hold (near a
    crease the grid may also flip a sign, but only by a hair)."""
    if not len(points):
        return 0.0
    pick = np.linspace(0, len(points) - 1, min(len(points), limit)).astype(np.int64)
    taps = (points[pick][None] + heights[:, None, None] * normals[pick][None]).reshape(-1, 3)
    g = grid(taps)
    e = exact.band(taps - exact.center, float(np.abs(heights).max()) + 2 * grid.cell)  # taps are within reach
    wrong = (np.sign(g) != np.sign(e)) & (np.abs(g - e) > grid.cell / 4)
    return float(wrong.mean())


def _check_grid_memory(points: np.ndarray, radius: float, taps_per_point: int, cell_ratio: float) -> None:
    """Refuse (``ResourceError``) a grid whose tap keys and dense index would not fit in memory."""
    from . import budget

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


@njit(cache=True, parallel=True)
def _trilinear(local, shape, cells, lookup, corners, values, out):
    """Trilinear SDF at grid-unit points into ``out``; NaN where a point has no built cell.

    (A flag set inside prange would not be seen after it: the NaN is the report.)
    """
    for p in prange(len(local)):
        out[p] = trilinear_at(local[p, 0], local[p, 1], local[p, 2], shape, cells, lookup, corners, values)


@njit(cache=True, inline="always")
def trilinear_at(x, y, z, shape, cells, lookup, corners, values):
    """The trilinear SDF at one grid-unit point (``SdfGrid``'s arrays; ``lookup`` empty: binary search
    of ``cells``); NaN where the point has no built cell.  Also calcAO's fused kernel (ao.py) reads it."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    fx, fy, fz = np.floor(x), np.floor(y), np.floor(z)
    i, j, k = int(fx), int(fy), int(fz)
    if i < 0 or j < 0 or k < 0 or i >= nx - 1 or j >= ny - 1 or k >= nz - 1:
        return np.nan
    key = i + nx * (j + ny * k)
    if len(lookup):
        row = lookup[key]
    else:
        row = np.searchsorted(cells, key)
        if row >= len(cells) or cells[row] != key:
            row = -1
    if row < 0:
        return np.nan
    tx, ty, tz = x - fx, y - fy, z - fz
    c = corners[row]
    x00 = values[c[0]] * (1 - tx) + values[c[1]] * tx
    x10 = values[c[2]] * (1 - tx) + values[c[3]] * tx
    x01 = values[c[4]] * (1 - tx) + values[c[5]] * tx
    x11 = values[c[6]] * (1 - tx) + values[c[7]] * tx
    return (x00 * (1 - ty) + x10 * ty) * (1 - tz) + (x01 * (1 - ty) + x11 * ty) * tz
