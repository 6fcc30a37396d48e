"""Embree scenes of triangle meshes: the ray queries of the ray-traced estimator, the projection of
high-to-low bakes and the preview's primary rays.  Embree comes through embreex (a dependency)."""

from __future__ import annotations

import numpy as np

from aobake.core.errors import SettingsError

OFFSET = 1e-4  # rays start this fraction of R off the surface along its normal (no self-hits)
NEAR = 1e-6    # and count hits from this fraction of R along the ray: a ray that starts in a face (a vertex
               # where faces of other parts meet flat, as at the foot of a sheet) does not hit it at t = 0


def embree_scene(vertices: np.ndarray, faces: np.ndarray):
    """An Embree scene of the occluders, shifted to ``center`` for float32 precision; (scene, center)."""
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
