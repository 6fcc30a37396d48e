"""The exact signed distance to a triangle mesh: the reference every other field is checked against.

Sign convention (owned here): negative inside.  The sign comes from the generalized winding number
(libigl's fast winding number): a point is inside where |w| > 1/2.  That stays right on open meshes,
triangle soups, overlapping parts and inside-out shells (|w| ignores orientation), where ray parity and
pseudo-normal signs break.  On one large closed shell, where w is an integer, it is counted exactly by
ray crossings instead (``fields.crossings``: no tree of its own).  Distances are exact double precision
point-mesh distances (libigl's AABB tree, or fcpw's bounded closest-point search where a bound is known).
Coordinates are shifted to the scene's centre first, so far-from-origin assets keep their precision.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor

import igl
import numpy as np

from aobake.fields import crossings
from aobake.geometry.bounds import row_bounds
from aobake.geometry.closest import ClosestPoints, closest_points
from aobake.geometry.rays import embree_scene

CHUNK = 1 << 20  # points per libigl call: bounds temporary memory (~100 MB)
FAR = 1e30       # the distance where there is no occluder at all (finite, so 0 * FAR stays 0)
# |winding number| within this of 1/2 is re-evaluated: the cheap expansion errs by up to 0.46 on the taps of
# open CAD shells (ADIS16480.STL; 0.27 mode5, 0.22 the truck), and a margin of 0.25 left a tap 0.001 short of
# the wrong side; 0.35 leaves every clear tap of those 0.2 or more (tests/test_hard_cases.py) for a few
# percent more taps settled (ADIS16480 10.5 -> 10.9%, the truck 7.1 -> 8.0%).
SIGN_MARGIN = 0.35


class ExactSdf:
    """The exact signed distance to a triangle mesh, callable on (N, 3) world points."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, solid_faces: np.ndarray | None = None,
                 band: bool = False, closest=None, winding=None):
        """Distances to ``faces``; the sign from the winding number of ``solid_faces`` (default: ``faces``).

        ``band``: ``band`` will be called, so its closest-point tree and the winding number's are built now,
        each in a thread of its own, while the caller goes on (marking a grid's cells), and each tree is
        waited for where it is first used.  fcpw and libigl hold the GIL while they build (and fcpw while it
        searches: a spinning Python thread stalls for the whole call), so the threads overlap only the
        caller's work outside the GIL (Embree's rays, numpy's large operations).  ``closest``: what builds the
        band's bounded closest-point search from (vertices, faces) (default ``geometry.closest.closest_points``,
        fcpw); ``winding``: what builds the winding number's from (vertices, solid faces) (default: ray crossings
        in the mesh's Embree scene for one large closed shell, ``fields.crossings``; libigl's
        ``FastWindingNumberBVH`` for anything else).  The CUDA backend's both run on the GPU."""
        self.center = row_bounds(vertices).mean(axis=0) if len(vertices) else np.zeros(3)
        self.vertices = np.ascontiguousarray(vertices - self.center, np.float64)
        self.faces = np.ascontiguousarray(faces, np.int64)
        self.solid = self.faces if solid_faces is None else np.ascontiguousarray(solid_faces, np.int64)
        self.queries = 0
        # Trees are built once (rebuilding per call cost ~1.3 s on 1.1M triangles), and only when used: a
        # grid bake reads distances through ``band`` alone, and never builds libigl's AABB tree (1.1 s).
        self._tree = None
        self._closest = closest or closest_points
        self._fcpw = _Built(self._closest, self.vertices, self.faces, when="thread" if band else "first use") \
            if len(self.faces) else None
        whole = self.solid is self.faces or (self.solid.shape == self.faces.shape
                                             and np.array_equal(self.solid, self.faces))
        build = winding or functools.partial(_default_winding, vertices if whole else None, self.center)
        self._winding = (_Built(build, self.vertices, self.solid, when="thread" if band else "now")
                         if len(self.solid) else None)

    @property
    def winding(self):
        """The winding number's tree (libigl's ``FastWindingNumberBVH`` or the backend's), None without a
        solid."""
        return None if self._winding is None else self._winding.result()

    exact_at_taps = True  # the reference: exact at any point

    def counts(self) -> dict:
        """The report's figures of this field as a field (its queries are the Occlusion's own count)."""
        return {}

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
        out = np.full(len(points), limit)
        for start in range(0, len(points) if len(self.faces) else 0, CHUNK):
            q = points[start:start + CHUNK]
            d = self._distance(q) if scene is None else scene.query(q, limit)
            out[start:start + CHUNK] = np.minimum(d, limit)
        return out

    def closest_band(self, points: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray] | None:
        """``unsigned_band`` at points already shifted by ``-center`` (in a coherent order, as a grid's keys),
        with the closest triangle of each (-1 where none is within ``limit``); None where the search gives no
        triangles (no fcpw, or a backend's own search)."""
        scene = self._closest_points()
        if not isinstance(scene, ClosestPoints):
            return None
        self.queries += len(points)
        distance, face, _ = scene.query(np.asarray(points, np.float64), limit, closest=True, with_points=False)
        return np.minimum(distance, limit), face

    def tree(self):
        """libigl's AABB tree of the faces, built on first use."""
        if self._tree is None:
            self._tree = igl.AABB()
            self._tree.init(self.vertices, self.faces)
        return self._tree

    def sign(self, points: np.ndarray) -> np.ndarray:
        """-1 inside (|winding number| > 1/2), +1 outside, at local points."""
        return inside_sign(self.winding_number(points))

    def winding_number(self, points: np.ndarray, settle: bool = True) -> np.ndarray:
        """The generalized winding number of the solid at local points (0 everywhere without one).

        The fast winding number's cheaper expansion (accuracy 1: 4x faster on the truck's large
        triangles; its error on taps up to 0.46, ``SIGN_MARGIN``) is re-evaluated at libigl's default accuracy wherever its
        magnitude falls within ``SIGN_MARGIN`` of the 1/2 threshold, so only values that could flip the
        sign pay the full cost; ``settle=False``: the cheap values alone.
        """
        if self.winding is None:
            return np.zeros(len(points))
        q = np.ascontiguousarray(points, np.float64)
        w = self.winding.winding_number(q, 1.0)
        near = _doubtful(w) if settle else np.zeros(0, bool)
        if near.any():
            w[near] = self.winding.winding_number(np.ascontiguousarray(q[near]), 2.0)
        return w

    def clear_sign(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``sign`` at local points from the cheap expansion alone, and where that is certain (its
        magnitude more than ``SIGN_MARGIN`` from 1/2).  Left uncertain: points where the winding number
        itself is near 1/2, around the rims of open shells (on an open CAD part, ADIS16480.STL, a fifth of
        its taps, whose full evaluation costs 150 us each)."""
        w = self.winding_number(points, settle=False)
        return inside_sign(w), ~_doubtful(w)

    def _closest_points(self):
        """The bounded closest-point scene of the faces (``geometry.closest``: the one the projection built
        for the same mesh, if any); None without fcpw or faces."""
        return None if self._fcpw is None else self._fcpw.result()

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


def _doubtful(w: np.ndarray) -> np.ndarray:
    """Where the cheap expansion's winding number could lie on either side of 1/2 (``SIGN_MARGIN``)."""
    return np.abs(np.abs(w) - 0.5) < SIGN_MARGIN


def inside_sign(w: np.ndarray) -> np.ndarray:
    """-1 where |winding number| > 1/2 (inside), +1 elsewhere."""
    return np.where(np.abs(w) > 0.5, -1.0, 1.0)


def exact_field(exact: ExactSdf, points: np.ndarray, normals: np.ndarray, radius: float, settings) -> ExactSdf:
    """The field "exact" (registry.FIELDS): the exact SDF itself, read at every tap."""
    return exact


def _default_winding(world: np.ndarray | None, center: np.ndarray, vertices: np.ndarray, faces: np.ndarray):
    """The winding number's tree of the solid (``vertices``, ``world`` shifted by ``-center``): ray
    crossings in the Embree scene of ``world`` for one closed shell of ``crossings.MIN_TRIANGLES`` or more,
    where the solid is all the field's triangles (``world`` given: the scene the projection and the hidden
    samples' rays trace, built once), else libigl's."""
    large = world is not None and len(faces) >= crossings.MIN_TRIANGLES
    if large and crossings.closed_shell(faces, len(vertices)):
        extent = float(np.linalg.norm(np.subtract(*row_bounds(vertices)[::-1])))
        return crossings.CrossingWinding(embree_scene(world, faces), center, extent)
    return _libigl_winding(vertices, faces)


def _libigl_winding(vertices: np.ndarray, faces: np.ndarray):
    tree = igl.FastWindingNumberBVH()
    tree.init(vertices, faces)
    return tree


class _Built:
    """What ``build(*args)`` makes, built ``when``: "now", in a "thread" of its own (waited for at the first
    ``result()``, which raises what the build raised) or at the "first use"."""

    def __init__(self, build, *args, when: str):
        self._build, self._args, self._future, self._done = build, args, None, False
        if when == "now":
            self.result()
        elif when == "thread":
            pool = ThreadPoolExecutor(max_workers=1)
            self._future = pool.submit(build, *args)
            pool.shutdown(wait=False)

    def result(self):
        if not self._done:
            self._value = self._future.result() if self._future is not None else self._build(*self._args)
            self._done, self._future, self._args = True, None, ()
        return self._value
