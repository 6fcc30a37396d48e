"""The ray-traced reference: cosine-weighted hemisphere visibility within the AO radius (Embree).

For a point p with unit normal n, ``rays`` directions are drawn from the
cosine-weighted hemisphere around n (stratified: one per cell of a
sqrt(rays) x sqrt(rays) grid over the unit square when rays is a square, else
plain random), each traced from p for at most the radius R.  AO is the share
that escapes: 1 = unoccluded, as calcAO's convention.  This is what Blender,
Substance or Embree-based bakers compute (with a distance limit R), up to
their sampling; the Monte Carlo standard error of one sample is
sqrt(ao (1 - ao) / rays) (lower with stratification).

Embree comes through embreex (a dependency; it also renders ``aobake preview``).
Deterministic: the directions come from a fixed seed.
"""

from __future__ import annotations

import numpy as np

from aobake.estimators.base import AoResult
from aobake.geometry.rays import NEAR, OFFSET, embree_scene
from aobake.sampling.vertices import groups_of_equal_rows

CHUNK_RAYS = 1 << 23  # rays per Embree call: bounds temporary memory (~400 MB)


class RayTraced:
    """The estimator "raytrace" (registry.ESTIMATORS): ``settings.rays`` rays per sample against the
    occluding triangles."""

    name = "raytrace"

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult:
        return raytrace_ao(occlusion.vertices, occlusion.occluders, samples.points, samples.normals, radius,
                           settings.rays, samples.active, lift=lift_directions(samples))


def lift_directions(samples) -> np.ndarray:
    """Along what each sample's rays start off the surface (``OFFSET`` radii): a vertex sample's the mean of
    the probe normals of the samples at its exact position across parts, else (where that mean leans away
    from its own normal, or vanishes) within its part, else its own normal; other samples' their normals.

    A vertex of a hard edge is split, one copy per face group, each with its face's normal.  Lifted along
    its own normal, a copy stays in the plane of the other face, and every ray "hits" that face at t = 0:
    Embree counts those (the truck's vertex AO read 0.573 where a ray test without them gave 0.665).  Lifted
    along the mean normal it is off both faces: at a convex edge the hemisphere is free of the other face,
    as it is at the edge itself, and at a concave one the rays into the other face meet it.  The faces may
    lie in different parts (the truck's body is several primitives, one per material: 4% of its rays
    from such seams still hit at t = 0: its 1024-ray reference 0.601 -> 0.626); where parts
    meet back to back (two boxes stacked) the mean across them may vanish, and the part's own is used."""
    normals = samples.normals
    if not samples.at_vertices or not len(normals):
        return normals
    lift = normals.copy()
    part = np.zeros(len(normals)) if samples.part is None else samples.part.astype(np.float64)
    for key in (np.column_stack([part, samples.points]), samples.points):  # within its part, then across parts
        mean, good = _mean_normals(normals, groups_of_equal_rows(key))
        lift[good] = mean[good]
    return lift


def _mean_normals(normals, group):
    """The unit mean of ``normals`` over each row's group, and where it is usable (it leans toward the row's
    own normal)."""
    mean = np.zeros((int(group.max()) + 1, 3))
    for axis in range(3):
        mean[:, axis] = np.bincount(group, weights=normals[:, axis], minlength=len(mean))
    mean = mean[group]
    length = np.linalg.norm(mean, axis=1)
    good = (length > 1e-9) & ((mean * normals).sum(axis=1) > 1e-6 * np.maximum(length, 1e-300))
    mean[good] /= length[good, None]
    return mean, good


def raytrace_ao(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray, radius: float,
                rays: int = 256, active: np.ndarray | None = None, seed: int = 0, built=None,
                lift: np.ndarray | None = None) -> AoResult:
    """Ray-traced AO at ``points`` along unit ``normals`` against triangles (vertices, faces); ``built``:
    their ``embree_scene`` if the caller has it; ``lift``: the directions the rays' origins are lifted
    along (``lift_directions``; default the normals)."""
    lift = normals if lift is None else lift
    scene, center = built if built is not None else embree_scene(vertices, faces)
    n = len(points)
    on = np.flatnonzero(np.ones(n, bool) if active is None else active)
    ao = np.ones(n)
    rng = np.random.default_rng(seed)
    chunk = max(1, CHUNK_RAYS // rays)
    for start in range(0, len(on), chunk):
        idx = on[start:start + chunk]
        if len(faces):
            ao[idx] = _visible(scene, points[idx] - center, normals[idx], lift[idx], radius, rays, rng)
    return AoResult(ao=ao, evaluations=int(len(on) * rays), stopped=0)


def cosine_directions(normals: np.ndarray, rays: int, rng: np.random.Generator, dtype=np.float64) -> np.ndarray:
    """(m, rays, 3) unit directions, cosine-distributed about each normal, stratified when rays is a square.

    The uniforms are float64 whatever ``dtype``; the directions are made in ``dtype`` as one product of each
    sample's local (x, y, z) with its frame (float32 for Embree: the truck's hidden texels at 2048^2, 30M
    rays, 3.5 -> 2.3 s under cProfile)."""
    m = len(normals)
    side = int(round(np.sqrt(rays)))
    if side * side == rays:
        cells = np.arange(rays)
        u1 = (cells // side + rng.random((m, rays))) / side
        u2 = (cells % side + rng.random((m, rays))) / side
    else:
        u1, u2 = rng.random((m, rays)), rng.random((m, rays))
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    tangent = np.cross(normals, helper)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    bitangent = np.cross(normals, tangent)
    local = np.empty((m, rays, 3), dtype)
    local[..., 0] = r * np.cos(phi)
    local[..., 1] = r * np.sin(phi)
    local[..., 2] = np.sqrt(np.maximum(1 - u1, 0))
    frame = np.stack([tangent, bitangent, normals], axis=1).astype(dtype)  # (m, 3, 3): rows t, b, n
    return np.matmul(local, frame)


def _visible(scene, points, normals, lift, radius, rays, rng):
    dirs = cosine_directions(normals, rays, rng, np.float32).reshape(-1, 3)
    origins = np.repeat((points + lift * (OFFSET * radius)).astype(np.float32), rays, axis=0)
    origins += dirs * np.float32(NEAR * radius)  # (embreex sets no near bound: the ray starts there instead)
    hit = scene.run(origins, dirs,
                    dists=np.full(len(origins), radius * (1 - NEAR), np.float32), query="OCCLUDED")
    return 1.0 - (np.asarray(hit).reshape(-1, rays) != -1).mean(axis=1)
