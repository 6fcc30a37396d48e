"""How well vertex AO shows the surface's AO: its interpolation against dense ray-traced AO over the surface.

A viewer interpolates vertex values linearly over each triangle, so a vertex bake is judged where it is
seen: at points spread uniformly by area over the surface (``points``, drawn from a seed), each with the
barycentric interpolation of its triangle's vertex values, against the ray tracer's AO there
(``estimators.raytrace``, ``rays`` cosine rays within the radius, along the interpolated shading normal).
Used by ``benchmarks/vertex_fit.py`` and the accuracy study's vertex-fit section.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.estimators.raytrace import raytrace_ao
from aobake.io.scene import Scene
from aobake.sampling.surface import interpolated
from aobake.sampling.vertices import vertex_samples


@dataclass(frozen=True)
class SurfaceReference:
    """Ray-traced AO at random surface points: their triangles ``face`` (N,), barycentrics ``bary`` (N, 3),
    AO ``ao`` (N,) and the rays per point."""

    face: np.ndarray
    bary: np.ndarray
    ao: np.ndarray
    rays: int


def random_surface_points(scene: Scene, count: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """(face, bary): ``count`` points uniform by area over the scene's triangles (from ``seed``)."""
    rng = np.random.default_rng(seed)
    area = 0.5 * np.linalg.norm(scene.face_cross(), axis=1)
    face = rng.choice(len(area), size=count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    return face, np.column_stack([1 - r1, r1 * (1 - r2), r1 * r2])


def surface_reference(scene: Scene, radius: float, count: int = 100_000, rays: int = 128,
                      seed: int = 7) -> SurfaceReference:
    """Ray-traced AO (``rays`` rays) at ``count`` random surface points, along the interpolated normals."""
    face, bary = random_surface_points(scene, count, seed)
    corners = scene.faces[face]
    points = interpolated(bary, scene.vertices[corners])
    normals = interpolated(bary, vertex_samples(scene).normals[corners])
    length = np.linalg.norm(normals, axis=1)
    cross = scene.face_cross()[face]
    flat = length <= 1e-9
    normals[flat] = cross[flat] / np.linalg.norm(cross[flat], axis=1, keepdims=True)
    normals[~flat] /= length[~flat, None]
    ao = raytrace_ao(scene.vertices, scene.occluder_faces(False), points, normals, radius, rays, seed=seed + 1).ao
    return SurfaceReference(face, bary, ao, rays)


def interpolation_error(scene: Scene, vertex_ao: np.ndarray, reference: SurfaceReference) -> float:
    """Mean |interpolated vertex AO - ray-traced AO| over the reference's points."""
    shown = (reference.bary * np.asarray(vertex_ao, np.float64)[scene.faces[reference.face]]).sum(axis=1)
    return float(np.abs(shown - reference.ao).mean())
