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
Deterministic: each sample's directions come from a hash of its key (``point_keys``) and a fixed seed, so
they are the asset's, the same wherever it stands, on any machine and with any threads, and one sample
leaving the bake shifts no other's rays (drawn in one sequence, two vertices of the bunny scaled by 1e-3
that lost their normals gave 12,808 others other rays).

Bent normals (``--maps bent-normal``): the mean of the directions that escape, normalised (the normal where
none does).  The directions are cosine-distributed, so their plain mean is the cosine-weighted mean open
direction: the reference the cones' bent normals are measured against.
"""

from __future__ import annotations

import numpy as np

from aobake.core.hashing import splitmix64
from aobake.core.jit import njit, prange, use_kernel
from aobake.estimators.base import AoResult, unit_or, wants
from aobake.geometry.rays import NEAR, OFFSET, embree_scene, in_threads
from aobake.sampling.vertices import groups_of_equal_rows, rows_like

CHUNK_RAYS = 1 << 23  # rays per Embree call: bounds temporary memory (~400 MB)


class RayTraced:
    """The estimator "raytrace" (registry.ESTIMATORS): ``settings.rays`` rays per sample against the
    occluding triangles."""

    name = "raytrace"
    sees_hidden = True  # its rays see what a field can't (``estimators.stage``)

    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult:
        return raytrace_ao(occlusion.vertices, occlusion.occluders, samples.points, samples.normals, radius,
                           settings.rays, samples.active, built=occlusion.rays, lift=lift_directions(samples),
                           keys=point_keys(samples.points, occlusion.vertices),
                           bent=wants(settings, "bent-normal"))


def lift_directions(samples, rows: np.ndarray | None = None) -> np.ndarray:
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
    meet back to back (two boxes stacked) the mean across them may vanish, and the part's own is used.

    ``rows``: the lifts of those samples alone, (len(rows), 3), from the samples at their positions alone
    (``rows_like``: the 1.1M bunny's hidden vertices' lifts 0.46 s -> a few ms)."""
    normals = samples.normals
    if not samples.at_vertices or not len(normals):
        return normals if rows is None else normals[rows]
    points, part = samples.points, samples.part
    if rows is not None:
        near = np.flatnonzero(rows_like(points, points[rows]))
        points, normals, part = points[near], normals[near], None if part is None else part[near]
    lift = normals.copy()
    part = np.zeros(len(normals)) if part is None else part.astype(np.float64)
    for key in (np.column_stack([part, points]), points):  # within its part, then across parts
        mean, good = _mean_normals(normals, groups_of_equal_rows(key))
        lift[good] = mean[good]
    return lift if rows is None else lift[np.searchsorted(near, rows)]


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
                lift: np.ndarray | None = None, keys: np.ndarray | None = None, bent: bool = False) -> AoResult:
    """Ray-traced AO at ``points`` along unit ``normals`` against triangles (vertices, faces); ``built``:
    their ``embree_scene`` if the caller has it; ``lift``: the directions the rays' origins are lifted
    along (``lift_directions``; default the normals).

    ``keys``: each sample's rays are drawn from a hash of its key (``point_keys``) and ``seed``
    (``point_uniforms``), not from one sequence: samples at the same point (the copies of a vertex split at a
    seam) get the same rays, so the same AO, whatever their order, and the rays are the asset's wherever it
    stands.  ``bent``: the bent normals too (the mean escaping direction)."""
    lift = normals if lift is None else lift
    scene, center = built if built is not None else embree_scene(vertices, faces)
    n = len(points)
    on = np.flatnonzero(np.ones(n, bool) if active is None else active)
    ao = np.ones(n)
    bents = np.array(normals, np.float64) if bent else None
    rng = np.random.default_rng(seed)
    chunk = max(1, CHUNK_RAYS // rays)
    for start in range(0, len(on), chunk):
        idx = on[start:start + chunk]
        if len(faces):
            ao[idx], open_mean = _visible(scene, points[idx] - center, normals[idx], lift[idx], radius, rays, rng,
                                          None if keys is None else keys[idx], seed, bent)
            if bent:
                bents[idx] = unit_or(open_mean, normals[idx])
    return AoResult(ao=ao, evaluations=int(len(on) * rays), stopped=0, bent=bents)


KEY_CELLS = 1 << 12  # a key's cell: the occluders' bounding-box diagonal over this (``point_keys``)


def point_keys(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(N,) int64: the key each sample's rays are drawn from (``point_uniforms``): its cell, of a side of
    1/4096 of the bounding-box diagonal of the occluders' ``vertices``, counted from their least corner.  So
    a key is a function of the surface point in the asset's own frame: the copies of a vertex split at a
    seam or between parts share it, and so do the same points whatever their samples' order (a USD mesh's
    welded corners, a decoder's reordered vertices, a UDIM strip's texels); moving or scaling the whole input
    moves the frame with it.  A cell of a grid in world units did not (the teapot moved by 1e6 drew other
    rays for 128 of its 161 hidden vertices, by up to 24 8-bit steps); the sample's first twin's place among
    the samples did, but not across orders (the truck's 1,002 hidden vertices as USD: up to 32 steps).  The
    cell is large against the rounding at the input's own resolution, so rounding carries a point into
    another cell once in about 10^5 at 1e-3 of the size and 1e6 away (a cell of 1e-6 R: 10 of the teapot's
    161); samples closer than a cell share their rays, as neighbouring texels of one surface may."""
    points = np.asarray(points, np.float64)
    if not len(points):
        return np.zeros(0, np.int64)
    v = np.asarray(vertices, np.float64)
    lo = v.min(axis=0) if len(v) else np.zeros(3)
    size = float(np.linalg.norm(v.max(axis=0) - lo)) if len(v) else 1.0
    with np.errstate(invalid="ignore", over="ignore"):
        cell = np.floor((points - lo) * (KEY_CELLS / max(size, 1e-300)))
    cell = np.clip(np.nan_to_num(cell, nan=0.0), -(1 << 19), (1 << 19) - 1).astype(np.int64) + (1 << 19)
    return (cell[:, 0] << 40) | (cell[:, 1] << 20) | cell[:, 2]


def point_uniforms(keys: np.ndarray, rays: int, seed: int = 0):
    """(u1, u2), each (N, rays) in [0, 1): a hash (splitmix64) of each sample's key (``point_keys``), the
    ray and ``seed``; the same key gives the same numbers, on every machine and with any threads."""
    keys = np.asarray(keys, np.int64)
    u1, u2 = np.empty((len(keys), rays)), np.empty((len(keys), rays))
    hashes = _hash_uniforms if use_kernel(len(keys) * rays) else _hash_uniforms_numpy  # (numba's start: ~1 s)
    hashes(keys, np.uint64(seed), u1, u2)
    return u1, u2


def _hash_uniforms_numpy(keys, seed, u1, u2):
    """``_hash_uniforms`` for few rays (a small bake's hidden samples): the same integers, the same bits."""
    with np.errstate(over="ignore"):
        h = splitmix64(splitmix64(np.full(len(keys), seed, np.uint64)) ^ keys.astype(np.uint64))
        k, unit = np.arange(u1.shape[1], dtype=np.uint64), 1.0 / 9007199254740992.0
        u1[:] = (splitmix64(h[:, None] ^ (np.uint64(2) * k + np.uint64(1))) >> np.uint64(11)) * unit
        u2[:] = (splitmix64(h[:, None] ^ (np.uint64(2) * k + np.uint64(2))) >> np.uint64(11)) * unit


@njit(cache=True, parallel=True)
def _hash_uniforms(keys, seed, u1, u2):
    for i in prange(keys.shape[0]):
        h = _mix(_mix(seed) ^ np.uint64(keys[i]))
        for k in range(u1.shape[1]):
            u1[i, k] = (_mix(h ^ np.uint64(2 * k + 1)) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
            u2[i, k] = (_mix(h ^ np.uint64(2 * k + 2)) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _mix(z):
    """splitmix64's finaliser."""
    z = (z + np.uint64(0x9E3779B97F4A7C15))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def cosine_directions(normals: np.ndarray, rays: int, rng: np.random.Generator, dtype=np.float64,
                      uniforms=None) -> np.ndarray:
    """(m, rays, 3) unit directions, cosine-distributed about each normal, stratified when rays is a square.

    The uniforms are float64, drawn from ``rng`` in one sequence (whatever the threads), whatever ``dtype``,
    or ``uniforms`` (u1, u2) given;
    the directions are made from them by a compiled kernel, parallel over samples (float32 for Embree).
    numpy's temporaries took 1.25 s of the 1.7 s that 150k samples x 64 rays cost (the truck's hidden
    texels at 2048^2); the kernel takes under 0.1 s."""
    m = len(normals)
    side = int(round(np.sqrt(rays)))
    u1, u2 = (rng.random((m, rays)), rng.random((m, rays))) if uniforms is None else uniforms
    out = np.empty((m, rays, 3), dtype)
    kernel = _cosine_kernel if use_kernel(m * rays) else _cosine_numpy
    kernel(np.ascontiguousarray(normals, np.float64), u1, u2, side if side * side == rays else 0, out)
    return out


def _cosine_numpy(normals, u1, u2, side, out):
    """``_cosine_kernel`` for few rays: the same arithmetic, operation for operation (the same bits where
    numpy's cos and sin are the C library's, as here: tests/test_jit.py)."""
    nx, ny, nz = normals[:, 0], normals[:, 1], normals[:, 2]
    along_x = np.abs(nx) < 0.9
    hx, hy = np.where(along_x, 1.0, 0.0), np.where(along_x, 0.0, 1.0)
    tx, ty, tz = -nz * hy, nz * hx, nx * hy - ny * hx
    length = np.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx / length, ty / length, tz / length
    bx, by, bz = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
    a, c = u1, u2
    if side:
        k = np.arange(u1.shape[1])
        a = (k // side + a) / side
        c = (k % side + c) / side
    r, phi = np.sqrt(a), 2.0 * np.pi * c
    x, y, z = r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1.0 - a, 0.0))
    for axis, (t, b, n) in enumerate(((tx, bx, nx), (ty, by, ny), (tz, bz, nz))):
        out[:, :, axis] = x * t[:, None] + y * b[:, None] + z * n[:, None]


@njit(cache=True, parallel=True)
def _cosine_kernel(normals, u1, u2, side, out):
    """out[i, k]: the direction of uniforms (u1, u2)[i, k] (moved into stratum k of a side x side grid when
    ``side``) in the frame (t, b, n) of normals[i] (t = n x (x or y axis), b = n x t)."""
    for i in prange(normals.shape[0]):
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        tx, ty, tz, bx, by, bz = _frame(nx, ny, nz)
        for k in range(u1.shape[1]):
            out[i, k, 0], out[i, k, 1], out[i, k, 2] = _direction(u1[i, k], u2[i, k], k, side, tx, ty, tz, bx, by,
                                                                  bz, nx, ny, nz)


@njit(cache=True, inline="always")
def _frame(nx, ny, nz):
    """(t, b) of the frame (t, b, n) of unit normal n: t = n x (x or y axis), b = n x t."""
    hx, hy = (1.0, 0.0) if abs(nx) < 0.9 else (0.0, 1.0)
    tx, ty, tz = -nz * hy, nz * hx, nx * hy - ny * hx  # n x h, with h = (hx, hy, 0)
    length = np.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx / length, ty / length, tz / length
    return tx, ty, tz, ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx


@njit(cache=True, inline="always")
def _direction(a, c, k, side, tx, ty, tz, bx, by, bz, nx, ny, nz):
    """The cosine-distributed direction of uniforms (a, c) (in stratum k of a side x side grid when ``side``)
    in the frame (t, b, n)."""
    if side:
        a = (k // side + a) / side
        c = (k % side + c) / side
    r, phi = np.sqrt(a), 2.0 * np.pi * c
    x, y, z = r * np.cos(phi), r * np.sin(phi), np.sqrt(max(1.0 - a, 0.0))
    return x * tx + y * bx + z * nx, x * ty + y * by + z * ny, x * tz + y * bz + z * nz


def keyed_rays(keys, seed: int, normals, rays: int, starts, near):
    """(directions, origins), each (m * rays, 3) float32: the rays of ``_visible`` drawn from ``keys`` in one
    compiled pass: ``point_uniforms``' hash, ``cosine_directions``' arithmetic and the origins ``near`` along
    each from its sample's start, bit for bit those three steps' (tests/test_rays.py), without their
    (m, rays) float64 uniforms or the repeated starts (a ray-traced 1024^2 map: 0.4 s of 3.9)."""
    m = len(normals)
    side = int(round(np.sqrt(rays)))
    dirs, origins = np.empty((m * rays, 3), np.float32), np.empty((m * rays, 3), np.float32)
    _keyed_rays(np.asarray(keys, np.int64), np.uint64(seed), np.ascontiguousarray(normals, np.float64), rays,
                side if side * side == rays else 0, np.ascontiguousarray(starts, np.float32), np.float32(near), dirs,
                origins)
    return dirs, origins


@njit(cache=True, parallel=True)
def _keyed_rays(keys, seed, normals, rays, side, starts, near, dirs, origins):
    unit = 1.0 / 9007199254740992.0
    for i in prange(normals.shape[0]):
        h = _mix(_mix(seed) ^ np.uint64(keys[i]))  # as ``_hash_uniforms``
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        tx, ty, tz, bx, by, bz = _frame(nx, ny, nz)
        for k in range(rays):
            row = i * rays + k
            dirs[row, 0], dirs[row, 1], dirs[row, 2] = _direction(
                (_mix(h ^ np.uint64(2 * k + 1)) >> np.uint64(11)) * unit,
                (_mix(h ^ np.uint64(2 * k + 2)) >> np.uint64(11)) * unit, k, side, tx, ty, tz, bx, by, bz, nx, ny, nz)
            for axis in range(3):
                origins[row, axis] = starts[i, axis] + dirs[row, axis] * near


def _visible(scene, points, normals, lift, radius, rays, rng, keys=None, seed=0, bent=False):
    """(the share of each sample's ``rays`` cosine-distributed rays that escape within ``radius``, the sum
    of the escaping directions (m, 3) with ``bent``, else None); the rays drawn from ``keys`` and ``seed``
    (``point_uniforms``), else from ``rng``."""
    starts = scene.local(points + lift * (OFFSET * radius))  # (in the scene's frame)
    near = np.float32(NEAR * radius / scene.unit)  # (embreex sets no near bound: a ray starts that far along)
    if keys is not None and use_kernel(len(points) * rays):
        dirs, origins = keyed_rays(keys, seed, normals, rays, starts, near)
    else:
        uniforms = None if keys is None else point_uniforms(keys, rays, seed)
        dirs = cosine_directions(normals, rays, rng, np.float32, uniforms).reshape(-1, 3)
        del uniforms  # (two float64 per ray: gone before the rays are traced)
        origins = np.repeat(starts, rays, axis=0)
        origins += dirs * near
    blocked = np.empty(len(origins), np.bool_)

    def block(rows):  # the directions are drawn above, in one sequence: threads change no result
        hit = scene.run_local(origins[rows], dirs[rows], dists=np.full(rows.stop - rows.start, radius * (1 - NEAR)),
                              query="OCCLUDED")
        blocked[rows] = np.asarray(hit) != -1
    in_threads(len(origins), block)
    blocked = blocked.reshape(-1, rays)
    open_sum = np.einsum("mr,mri->mi", ~blocked, dirs.reshape(-1, rays, 3), dtype=np.float64) if bent else None
    return 1.0 - blocked.mean(axis=1), open_sum
