"""Bounded closest-point queries on a triangle mesh (fcpw): the distances of the SDF grid's band, and the
nearest high-poly point of a high-to-low bake's samples whose rays missed.

Both read the same mesh in a high-to-low bake, so the scene is kept: ``closest_points`` returns the one
built last when it is asked for the same vertices and triangles again (compared by a digest of their
bytes), which spares a second tree over millions of triangles (the 1.1M bunny: 1.7 s).
"""

from __future__ import annotations

from operator import attrgetter

import numpy as np

from aobake.geometry.kept import Kept

CHUNK = 1 << 20  # points per fcpw call: bounds the interaction list's memory
_DISTANCE, _FACE = attrgetter("d"), attrgetter("primitive_index")  # read from each of fcpw's interactions

_LAST = Kept()  # the ClosestPoints built last


class ClosestPoints:
    """fcpw's closest-point scene of ``faces`` over ``vertices`` (float32 on coordinates the caller has
    centred: their precision is the caller's)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import fcpw

        self.scene = fcpw.scene_3D()
        self.scene.set_object_count(1)
        self.scene.set_object_vertices(np.asarray(vertices, np.float32), 0)
        self.scene.set_object_triangles(np.asarray(faces, np.int32), 0)
        # split at the longest axis's centre: under half the surface-area heuristic's build time, searches 7%
        # slower (the 1.1M bunny: 0.32 against 0.76 s, 1.87 against 1.74 s; benchmarks/components.py --closest)
        self.scene.build(fcpw.aggregate_type.bvh_longest_axis_center, True)

    def query(self, points: np.ndarray, limit: float, closest: bool = False, with_points: bool = True):
        """Distances (N,) at ``points``, ``inf`` where no triangle is within ``limit``; with ``closest``
        also the triangle (N,) (-1 where none) and the closest point (N, 3) (None without ``with_points``:
        reading them back costs 3 us a point, more than a near search)."""
        import fcpw

        n = len(points)
        distance = np.empty(n)
        face = np.empty(n, np.int64) if closest else None
        point = np.empty((n, 3)) if closest and with_points else None
        for start in range(0, n, CHUNK):
            q = np.asfortranarray(points[start:start + CHUNK], np.float32)
            hits = fcpw.interaction_3D_list()
            self.scene.find_closest_points(q, np.full(len(q), limit * limit, np.float32), hits)
            rows = slice(start, start + len(q))
            distance[rows] = np.fromiter(map(_DISTANCE, hits), np.float64, len(q))
            if closest:
                face[rows] = np.fromiter(map(_FACE, hits), np.int64, len(q))
                if with_points:
                    point[rows] = np.array([h.p for h in hits], np.float64).reshape(len(q), 3)
        distance[~np.isfinite(distance) | (distance > 1e37)] = np.inf
        if closest:
            face[~np.isfinite(distance)] = -1
        return (distance, face, point) if closest else distance


def available() -> bool:
    try:
        import fcpw  # noqa: F401
    except ImportError:
        return False
    return True


def closest_points(vertices: np.ndarray, faces: np.ndarray) -> ClosestPoints | None:
    """A ``ClosestPoints`` of these (centred) vertices and triangles: the last one built if it is of the same
    arrays' contents; None without fcpw or triangles."""
    if not len(faces) or not available():
        return None
    v, f = np.ascontiguousarray(vertices, np.float32), np.ascontiguousarray(faces, np.int32)
    return _LAST.get((v, f), lambda: ClosestPoints(v, f))
