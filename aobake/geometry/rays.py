"""Embree scenes of triangle meshes: the ray queries of the ray-traced estimator, the projection of
high-to-low bakes and the preview's primary rays.  Embree comes through embreex (a dependency)."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from aobake.core.errors import SettingsError
from aobake.geometry.kept import Kept

OFFSET = 1e-4  # rays start this fraction of R off the surface along its normal (no self-hits)
BLOCK_RAYS = 1 << 16  # at least this many rays to a thread (``in_threads``)
NEAR = 1e-6    # and count hits from this fraction of R along the ray: a ray that starts in a face (a vertex
               # where faces of other parts meet flat, as at the foot of a sheet) does not hit it at t = 0


_LAST = Kept()  # the (scene, center) built last (geometry.closest keeps its tree alike)


def embree_scene(vertices: np.ndarray, faces: np.ndarray):
    """An Embree scene of the occluders, shifted to ``center`` for float32 precision; (scene, center).

    The one built last is returned when it is asked for the same vertices and triangles again (``Kept``):
    a high-to-low bake's projection and its hidden-sample rays read one scene of the high-poly mesh
    (embreex copies triangles one by one: 1.4 s for the 1.1M bunny, plus 0.6 s of BVH)."""
    vertices, faces = np.asarray(vertices), np.asarray(faces)
    return _LAST.get((vertices, faces), lambda: _build(vertices, faces))


def _build(vertices: np.ndarray, faces: np.ndarray):
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        raise SettingsError("ray tracing (--method raytrace, bench, preview) needs Embree through embreex, "
                            "which aobake depends on: pip install embreex") \
            from None
    center = (vertices.min(axis=0) + vertices.max(axis=0)) / 2 if len(vertices) else np.zeros(3)
    scene = rtcore_scene.EmbreeScene()
    if len(faces):
        TriangleMesh(scene, (vertices - center).astype(np.float32), faces.astype(np.int32))
    return scene, center


def in_threads(n: int, block) -> None:
    """``block(rows)`` over ``n`` rays in contiguous slices, one per core, each at least ``BLOCK_RAYS``:
    embreex releases the GIL (2M rays against igea: 5.3 s in one call, 2.9 s in two threads).  ``block``
    writes its rows' results itself."""
    threads = max(1, min(os.cpu_count() or 1, n // BLOCK_RAYS))
    edges = np.linspace(0, n, threads + 1).astype(np.int64)
    blocks = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
    if len(blocks) == 1:
        block(blocks[0])
        return
    with ThreadPoolExecutor(len(blocks)) as pool:
        list(pool.map(block, blocks))
