"""Stage 2, samples: the surface points AO is evaluated at, with their probe normals.

A vertex bake samples every vertex that a triangle uses.  The probe follows
the shading normal (calcao.md, "Normals"): the file's normal where it is
finite and non-zero, else the area-weighted normal of the faces around the
vertex, averaged over vertices at the same position within one part (so UV
seams don't split the normal).  STL stores no shared vertices, so there each
vertex keeps its own face's normal: flat shading, as STL is drawn.
Where adjacent faces cancel (inconsistent winding), the largest face's normal
is used.  A vertex with no usable normal at all (only zero-area faces) is not sampled:
its AO is 1 and the count is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core.hashing import splitmix64
from aobake.core.jit import njit, use_kernel
from aobake.geometry.bounds import row_bounds
from aobake.io.scene import Scene


@dataclass(frozen=True)
class Samples:
    """Surface points to evaluate.

    points:   (N, 3) float64 world positions.
    normals:  (N, 3) float64 unit probe directions (rows of ``~active`` are zero).
    active:   (N,) bool, False where there is nothing to evaluate (AO = 1).
    repaired: how many file normals were zero/non-finite and were recomputed.
    unusable: how many used vertices had no usable normal at all.
    part:     (N,) int64 index into ``Scene.parts`` of each sample's part (None: not known).
    at_vertices: one sample per mesh vertex, so samples may share a position (hard edges, UV seams).
    """

    points: np.ndarray
    normals: np.ndarray
    active: np.ndarray
    repaired: int = 0
    unusable: int = 0
    part: np.ndarray | None = None
    at_vertices: bool = False

    def __post_init__(self) -> None:
        n = len(self.points)
        if self.points.shape != (n, 3) or self.normals.shape != (n, 3) or self.active.shape != (n,):
            raise ValueError("Samples arrays must be (N, 3), (N, 3) and (N,)")
        for arr in (self.points, self.normals, self.active):
            arr.setflags(write=False)


def vertex_samples(scene: Scene) -> Samples:
    """One sample per scene vertex; vertices no triangle uses are inactive."""
    used = scene.used
    given = scene.normals
    good = np.isfinite(given).all(axis=1) & (np.linalg.norm(np.nan_to_num(given), axis=1) > 1e-12)
    normals = np.where(good[:, None], np.nan_to_num(given), 0.0)
    need = used & ~good
    had_normals = np.isfinite(given).all(axis=1)
    repaired = int((need & had_normals).sum())
    if need.any():
        # (in units of the scene's size squared, as the thresholds are: the bunny scaled by 1e-3 has faces of
        # 1e-12 square units, and two of its vertices lost their normals to a threshold in world units)
        area = max(scene.diagonal, 1e-300) ** 2
        computed = face_area_normals(scene, merge_positions=scene.format != "stl")
        normals[need] = computed[need] / area
        # Where faces cancel (inconsistent winding) or have no area, take the
        # largest adjacent face's normal instead.
        still = need & (np.linalg.norm(normals, axis=1) <= 1e-12)
        if still.any():
            normals[still] = largest_face_normal(scene)[still] / area
    length = np.linalg.norm(normals, axis=1)
    usable = used & (length > 1e-12)
    normals[usable] /= length[usable, None]
    normals[~usable] = 0.0
    part = np.repeat(np.arange(len(scene.parts)), [p.vertex_count for p in scene.parts])
    return Samples(points=scene.vertices.copy(), normals=normals, active=usable,
                   repaired=repaired, unusable=int((used & ~usable).sum()), part=part, at_vertices=True)


def largest_face_normal(scene: Scene) -> np.ndarray:
    """For each vertex, the (unnormalised) normal of its largest adjacent face."""
    v, f = scene.vertices, scene.faces
    cross = scene.face_cross()
    order = np.argsort(np.linalg.norm(cross, axis=1), kind="stable")
    best = np.full(len(v), -1)
    best[f[order].ravel()] = np.repeat(order, 3)  # later (larger) faces overwrite smaller ones
    out = np.zeros((len(v), 3))
    has = best >= 0
    out[has] = cross[best[has]]
    return out


def groups_of_equal_rows(rows: np.ndarray) -> np.ndarray:
    """A group index per row, equal rows sharing one (rows equal as numbers: -0.0 is 0.0; a NaN equals
    nothing).  The rows are sorted by a 64-bit hash of their bits (one argsort: the 1.6M scan's 800k vertices
    0.40 -> 0.22 s); where two different rows share a hash, by lexsort of the rows themselves (np.unique's
    numbering, 4x faster than np.unique(axis=0))."""
    if not len(rows):
        return np.zeros(0, np.int64)
    rows = np.asarray(rows)
    hashes = _row_hashes(rows)
    order = np.argsort(hashes, kind="stable")
    ranked, hashes = rows[order], hashes[order]
    same_hash = np.zeros(len(rows), bool)
    same_hash[1:] = hashes[1:] == hashes[:-1]
    new = np.ones(len(rows), bool)
    new[1:] = (ranked[1:] != ranked[:-1]).any(axis=1)
    if (same_hash & new).any():  # two different rows in one hash's run: sort the rows themselves
        order = np.lexsort(rows.T[::-1])
        ranked = rows[order]
        new[1:] = (ranked[1:] != ranked[:-1]).any(axis=1)
    group = np.empty(len(rows), np.int64)
    group[order] = np.cumsum(new) - 1
    return group


def rows_like(rows: np.ndarray, some: np.ndarray) -> np.ndarray:
    """(len(rows),) bool: a superset of the rows equal to a row of ``some`` (equal as ``groups_of_equal_rows``
    takes them): those whose hash one of ``some`` shares."""
    return np.isin(_row_hashes(np.asarray(rows)), _row_hashes(np.asarray(some)))


def _row_hashes(rows: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row's values (floats with -0.0 made 0.0), splitmix64 column by column."""
    if rows.dtype.kind == "f":
        bits = np.ascontiguousarray(rows.astype(np.float64) + 0.0).view(np.uint64)
    else:
        bits = np.ascontiguousarray(rows.astype(np.int64)).view(np.uint64)
    h = np.zeros(len(rows), np.uint64)
    with np.errstate(over="ignore"):
        for column in bits.T:
            h = splitmix64(h ^ column)
    return h


def face_area_normals(scene: Scene, merge_positions: bool = True) -> np.ndarray:
    """Area-weighted vertex normals (V, 3), not normalised; zero where no face has area.

    With ``merge_positions``, vertices at the same position (within 1e-9 of the scene's size) within one
    part share their accumulated normal.
    """
    v, f = scene.vertices, scene.faces
    cross = scene.face_cross()  # |cross| = 2 * area
    if merge_positions:
        part_of = np.zeros(len(v), np.float64)
        for i, part in enumerate(scene.parts):
            part_of[part.vertex_offset: part.vertex_offset + part.vertex_count] = i
        # Positions within 1e-9 of the scene's size are one: exact float equality is not translation-invariant
        # (faces of two bodies 1 ulp apart became equal 4 units away; found by test_properties).
        bounds = row_bounds(v) if len(v) else np.zeros((2, 3))
        lo = bounds[0]
        quantum = max(float(np.linalg.norm(bounds[1] - bounds[0])), 1e-300) * 1e-9
        group = groups_of_equal_rows(np.column_stack([part_of, np.round((v - lo) / quantum)]))
    else:
        group = np.arange(len(v))
    n_groups = int(group.max()) + 1 if len(group) else 0
    acc = np.zeros((n_groups, 3))
    if use_kernel(len(f)):
        _add_corners(group, f, cross, acc)
    else:
        corner_group = group[f].ravel()
        for axis in range(3):
            acc[:, axis] = np.bincount(corner_group, weights=np.repeat(cross[:, axis], 3), minlength=n_groups)
    return acc[group]


@njit(cache=True)
def _add_corners(group, faces, cross, acc):
    """acc[group[v]] += cross[t] at every corner v of every triangle t, in np.bincount's order (corner by
    corner, triangle by triangle): the same sums, bit for bit, without its (3F,) temporaries."""
    for t in range(len(faces)):
        for k in range(3):
            g = group[faces[t, k]]
            acc[g, 0] += cross[t, 0]
            acc[g, 1] += cross[t, 1]
            acc[g, 2] += cross[t, 2]
