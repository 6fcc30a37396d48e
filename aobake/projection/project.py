"""Projection: the high-poly point each low-poly sample stands for, and the high-poly normal there.

Without a cage, by default (``--projection outside-in``), one ray starts ``front`` out along each low-poly
sample's projection normal and runs inward past the sample for ``back``: the first hit wins, as from a cage
of the low pushed out by ``front``.  With ``--projection nearest`` a ray leaves each sample both ways,
forward for at most ``front`` and backward for at most ``back``, and the nearer hit wins.  The projection
normal is the low-poly normal smoothed across hard edges (area-weighted over every vertex at the same
position: ``smooth_normals``), so a split edge does not tear the projection; the shading normals stay as
they are.
With a cage (LOW's topology, pushed out), the ray runs from the sample's cage point towards the sample,
and on past it for at most ``back``: the first hit wins, as Substance, Marmoset and xNormal do.

A sample whose ray hits nothing falls back to the nearest high-poly point within max(front, back); what
still misses keeps AO 1.  Rays are Embree's (float32, on coordinates centred on the high mesh); the hit
point is rebuilt in float64 from the hit triangle's barycentrics, so it lies on the high surface, and the
normal there interpolates the high mesh's vertex normals.  Projection stays inside a bake group: each
group's samples see only their group's high-poly faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from aobake.core.jit import njit, prange
from aobake.geometry.closest import closest_points
from aobake.geometry.rays import embree_scene, first_hits
from aobake.io.scene import Scene
from aobake.sampling.vertices import Samples, face_area_normals

CHUNK = 1 << 19  # samples projected at a time (bounds temporaries to ~50 MB)


@dataclass(frozen=True)
class Projection:
    """Where each low-poly sample lands on the high-poly surface.

    samples:  the high-poly points (N, 3), unit high-poly normals, ``active`` where found, and ``part``
              (the HIGH part hit), in the low-poly samples' order: what calcAO evaluates.
    hit:      (N,) bool, found along the ray (or the cage's ray).
    fallback: (N,) bool, no ray hit: the nearest high-poly point within the ray distance.
    missed:   (N,) bool, active low-poly samples with neither (AO 1).
    """

    samples: Samples
    hit: np.ndarray
    fallback: np.ndarray
    missed: np.ndarray

    def counts(self) -> dict:
        return {"projected_hits": int(self.hit.sum()), "projected_fallbacks": int(self.fallback.sum()),
                "projected_misses": int(self.missed.sum())}


def smooth_normals(scene: Scene, shading: np.ndarray) -> np.ndarray:
    """(V, 3) unit projection normals: area-weighted face normals summed over every vertex at the same
    position within a part (smooth across hard edges and UV seams); ``shading`` where that sums to zero."""
    summed = face_area_normals(scene, merge_positions=True)
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    out = np.divide(summed, length, out=np.zeros_like(summed), where=length > 0)
    flat = length[:, 0] <= 0
    out[flat] = shading[flat]
    return out


def project(points: np.ndarray, directions: np.ndarray, active: np.ndarray, sample_group: np.ndarray,
            high: Scene, high_normals: np.ndarray, face_group: np.ndarray, front: float, back: float,
            cage: np.ndarray | None = None, outside_in: bool = False) -> Projection:
    """Project low-poly samples (``points``, unit projection ``directions``, ``active``; ``sample_group``
    the bake group of each, -1 for none) onto ``high`` (its vertex ``high_normals``; ``face_group`` the
    group of each face), within ``front`` and ``back``; ``cage``: each sample's cage point; ``outside_in``
    (without a cage): the first hit of one ray from ``front`` out along the normal, inward, as from a cage
    of the low pushed out by ``front``, not the nearer of a ray each way."""
    n = len(points)
    face = np.full(n, -1, np.int64)
    bary = np.zeros((n, 2))
    hit = np.zeros(n, bool)
    fallback = np.zeros(n, bool)
    reach = max(front, back)
    wanted = active & (sample_group >= 0)
    present = np.flatnonzero(np.bincount(sample_group[wanted], minlength=1))  # (bincount: no sort of N rows)
    for g in present:
        faces_g = np.flatnonzero(face_group == g)
        todo = np.flatnonzero(wanted if len(present) == 1 else wanted & (sample_group == g))
        if not len(faces_g) or not len(todo):
            continue
        own = high.faces if len(faces_g) == len(high.faces) else high.faces[faces_g]  # (one group: no copy)
        scene, center = embree_scene(high.vertices, own)
        for start in range(0, len(todo), CHUNK):
            rows = todo[start:start + CHUNK]
            origin = cage[rows] if cage is not None else points[rows] + front * directions[rows] if outside_in else None
            f, uv = _cast(scene, points[rows] - center, directions[rows], front, back,
                          None if origin is None else origin - center)
            found = f >= 0
            face[rows[found]] = faces_g[f[found]]
            bary[rows[found]] = uv[found]
            hit[rows[found]] = True
        lost = todo[~hit[todo]]
        if len(lost):
            f, uv, d = _nearest(high.vertices - center, own, points[lost] - center, reach)
            near = d <= reach
            face[lost[near]] = faces_g[f[near]]
            bary[lost[near]] = uv[near]
            fallback[lost[near]] = True
    found = hit | fallback
    out_points, out_normals, usable = _landing(np.asarray(points, np.float64), face, bary, found, high.vertices,
                                               high.faces, high_normals, high.face_cross())
    part_of_face = np.repeat(np.arange(len(high.parts)), [p.face_count for p in high.parts])
    part = np.zeros(n, np.int64)
    part[found] = part_of_face[face[found]]
    samples = Samples(points=out_points, normals=out_normals, active=usable, part=part)
    return Projection(samples, hit & usable, fallback & usable, active & ~usable)


@njit(cache=True, parallel=True)
def _landing(points, face, bary, found, vertices, faces, vertex_normals, face_cross):
    """The high-poly point and unit normal where each ``found`` sample landed (``face``, barycentrics
    ``bary``): the triangle's point, its vertex normals interpolated (its own normal where they cancel);
    ``usable`` where that normal exists.  Other samples keep their point and a zero normal."""
    n = len(points)
    out_points = points.copy()
    out_normals = np.zeros((n, 3))
    usable = np.zeros(n, np.bool_)
    for i in prange(n):
        if not found[i]:
            continue
        f = face[i]
        u, v = bary[i, 0], bary[i, 1]
        w0 = 1.0 - u - v
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        nx = ny = nz = 0.0
        for d in range(3):
            out_points[i, d] = w0 * vertices[a, d] + u * vertices[b, d] + v * vertices[c, d]
        nx = w0 * vertex_normals[a, 0] + u * vertex_normals[b, 0] + v * vertex_normals[c, 0]
        ny = w0 * vertex_normals[a, 1] + u * vertex_normals[b, 1] + v * vertex_normals[c, 1]
        nz = w0 * vertex_normals[a, 2] + u * vertex_normals[b, 2] + v * vertex_normals[c, 2]
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length <= 1e-12:  # no usable vertex normals there: the triangle's own
            nx, ny, nz = face_cross[f, 0], face_cross[f, 1], face_cross[f, 2]
            length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length > 0.0:
            out_normals[i, 0], out_normals[i, 1], out_normals[i, 2] = nx / length, ny / length, nz / length
            usable[i] = True
    return out_points, out_normals, usable


def _cast(scene, points, directions, front, back, cage):
    """(face index or -1, (u, v) barycentrics) of each sample's ray hit."""
    if cage is None:
        ahead = first_hits(scene, points, directions, front)
        behind = first_hits(scene, points, -directions, back)
        use_behind = ((behind[2] < ahead[2]) & (behind[0] >= 0)) | (ahead[0] < 0)
        face = np.where(use_behind, behind[0], ahead[0])
        uv = np.where(use_behind[:, None], behind[1], ahead[1])
        return face, uv
    toward = points - cage
    length = np.linalg.norm(toward, axis=1)
    flat = length <= 1e-12 * max(1.0, float(np.abs(points).max(initial=0.0)))
    origins = np.where(flat[:, None], points + front * directions, cage)
    dirs = np.where(flat[:, None], -directions, toward / np.maximum(length, 1e-300)[:, None])
    face, uv, _ = first_hits(scene, origins, dirs, np.where(flat, front, length) + back)
    return face, uv


def _nearest(vertices, faces, points, reach):
    """(face, (u, v) barycentrics of the closest point, distance) on the triangles, for each point; a point
    with no triangle within ``reach`` gets face -1 and distance inf.  The search is fcpw's, bounded by
    ``reach``, in the scene the field reuses (``geometry.closest``); libigl's AABB tree without fcpw."""
    v, f = np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int64)
    p = np.ascontiguousarray(points, np.float64)
    search = closest_points(v, f)
    if search is not None:
        d, face, closest = search.query(p, reach, closest=True)
    else:
        tree = igl.AABB()
        tree.init(v, f)
        d2, face, closest = tree.squared_distance(v, f, p)
        face, d = np.asarray(face, np.int64).ravel(), np.sqrt(np.maximum(np.asarray(d2).ravel(), 0.0))
    ok = face >= 0
    uv = np.zeros((len(p), 2))
    tri = f[face[ok]]
    uv[ok] = _barycentric(np.asarray(closest)[ok], v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])
    return face, uv, d


def _barycentric(p, a, b, c):
    """(u, v): the weights of b and c of points ``p`` on triangles (a, b, c) (degenerate ones: (0, 0))."""
    e0, e1, e2 = b - a, c - a, p - a
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = (e2 * e0).sum(1), (e2 * e1).sum(1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 0
    safe = np.where(ok, den, 1.0)
    u = np.where(ok, (d11 * d20 - d01 * d21) / safe, 0.0)
    v = np.where(ok, (d00 * d21 - d01 * d20) / safe, 0.0)
    return np.clip(np.column_stack([u, v]), 0.0, 1.0)
