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


UNBOUNDED = 1e37  # a ray's length where it has none (embreex's own default)
_LAST = Kept()  # the (scene, center) built last (geometry.closest keeps its tree alike)


def embree_scene(vertices: np.ndarray, faces: np.ndarray):
    """An Embree scene of the occluders in their own frame (``RayScene``), and its ``center``: (scene, center).

    The one built last is returned when it is asked for the same vertices and triangles again (``Kept``):
    a high-to-low bake's projection and its hidden-sample rays read one scene of the high-poly mesh.
    The triangles go into the scene in one copy each (``_attach``)."""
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
    lo, hi = (vertices.min(axis=0), vertices.max(axis=0)) if len(vertices) else (np.zeros(3), np.zeros(3))
    center = (lo + hi) / 2
    unit = float(np.linalg.norm(hi - lo)) / 2 or 1.0
    scene = rtcore_scene.EmbreeScene()
    if len(faces):
        local = ((vertices - center) / unit).astype(np.float32)
        if not _attach(scene, local, faces):
            TriangleMesh(scene, local, faces.astype(np.int32))
    return RayScene(scene, unit), center


class RayScene:
    """An Embree scene of triangles in their own frame: float32 coordinates (x - center) / unit, ``unit`` half
    their bounds' diagonal, so that the same triangles moved or scaled anywhere are the same float32 numbers
    and every ray meets what it met before (in world units, float32 rounded the scaled triangles and rays
    otherwise: the truck scaled by 1000 baked 7 of its vertices up to 114 8-bit steps apart, their rays
    meeting other faces, or none, where they start in the plane of a face).

    ``run`` is embreex's, in the caller's centred world coordinates (x - center, float64 to keep that
    promise): origins and ray lengths are brought into the frame, distances (``tfar``) back to world units.
    ``run_local`` takes origins already in the frame (``local``): many rays from few points, in float32."""

    def __init__(self, scene, unit: float):
        self.embree = scene
        self.unit = unit

    def local(self, centred) -> np.ndarray:
        """(N, 3) float32: centred world points (x - center) in the frame."""
        return (np.asarray(centred, np.float64) / self.unit).astype(np.float32)

    def run(self, origins, directions, dists=None, query="INTERSECT", output=None):
        return self.run_local(self.local(origins), directions, dists, query, output)

    def run_local(self, local, directions, dists=None, query="INTERSECT", output=None):
        """``run`` from origins in the frame (``local``); ray lengths and distances in world units."""
        local = np.ascontiguousarray(local, np.float32)
        if dists is not None:
            dists = np.minimum(np.asarray(dists, np.float64) / self.unit, UNBOUNDED).astype(np.float32)
        res = self.embree.run(local, np.ascontiguousarray(directions, np.float32), dists=dists, query=query,
                              output=output)
        if output:
            res["tfar"] = np.asarray(res["tfar"], np.float64) * self.unit
        elif query == "DISTANCE":
            res = np.asarray(res, np.float64) * self.unit
        return res


# Embree 4's C API (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h)
_TRIANGLE, _INDEX, _VERTEX, _UINT3, _FLOAT3 = 0, 0, 1, 0x5003, 0x9003


def _attach(scene, vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Put the triangles into embreex's ``scene`` through Embree's C API, each buffer in one copy; False
    where that can't be done safely (then embreex's ``TriangleMesh`` does it).

    embreex copies vertices and triangles element by element at Python speed (1.1 s of the 1.6M-triangle
    scan's 1.2 s scene).  Its scene object holds the ``RTCScene`` handle right after the object header,
    followed by its public ``is_committed``; that layout is checked on the object itself (``_scene_handle``)
    before the handle is used, and the library is the very one embreex loaded."""
    lib = _library()
    handle = _scene_handle(scene) if lib is not None else None
    if (handle is None or len(vertices) >= 2 ** 32 or faces.max(initial=0) >= len(vertices)
            or faces.min(initial=0) < 0):
        return False
    import ctypes

    geometry = lib.rtcNewGeometry(lib.rtcGetSceneDevice(handle), _TRIANGLE)
    if not geometry:
        return False
    padded = np.zeros((len(vertices), 4), np.float32)  # embreex's own layout: 16-byte vertices
    padded[:, :3] = vertices
    triangles = np.ascontiguousarray(faces, np.uint32)
    for kind, fmt, array in ((_VERTEX, _FLOAT3, padded), (_INDEX, _UINT3, triangles)):
        stride = array.strides[0]
        buffer = lib.rtcSetNewGeometryBuffer(geometry, kind, 0, fmt, stride, len(array))
        if not buffer:
            lib.rtcReleaseGeometry(geometry)
            return False
        ctypes.memmove(buffer, array.ctypes.data, array.nbytes)
    lib.rtcCommitGeometry(geometry)
    lib.rtcAttachGeometry(handle, geometry)
    lib.rtcReleaseGeometry(geometry)
    return True


def _scene_handle(scene):
    """The ``RTCScene`` of an embreex ``EmbreeScene``, or None where its layout is not the one known: the
    handle in the pointer after the object header, ``is_committed`` (an int) in the next."""
    import ctypes

    head = ctypes.sizeof(ctypes.c_ssize_t) + ctypes.sizeof(ctypes.c_void_p)
    at = id(scene) + head + ctypes.sizeof(ctypes.c_void_p)
    if type(scene).__basicsize__ < at - id(scene) + ctypes.sizeof(ctypes.c_int) or scene.is_committed != 0:
        return None
    try:
        for probe in (12345, 0):  # the public attribute and the int where it should lie move together
            scene.is_committed = probe
            if ctypes.c_int.from_address(at).value != probe:
                return None
    finally:
        scene.is_committed = 0
    handle = ctypes.c_void_p.from_address(id(scene) + head).value
    return handle or None


_LIB = []


def _library():
    """Embree's shared library as embreex loaded it (ctypes, with the prototypes ``_attach`` calls), or None."""
    if _LIB:
        return _LIB[0]
    import ctypes

    lib = None
    path = _loaded_embree()
    if path is not None:
        try:
            lib = ctypes.CDLL(path)
            p, u = ctypes.c_void_p, ctypes.c_uint
            for name, res, args in (("rtcGetSceneDevice", p, [p]), ("rtcNewGeometry", p, [p, u]),
                                    ("rtcSetNewGeometryBuffer", p, [p, u, u, u, ctypes.c_size_t, ctypes.c_size_t]),
                                    ("rtcCommitGeometry", None, [p]), ("rtcAttachGeometry", u, [p, p]),
                                    ("rtcReleaseGeometry", None, [p])):
                fn = getattr(lib, name)
                fn.restype, fn.argtypes = res, args
        except (OSError, AttributeError):
            lib = None
    _LIB.append(lib)
    return lib


def _loaded_embree() -> str | None:
    """The path of the Embree 4 library mapped into this process (embreex's), from /proc/self/maps."""
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                name = line.rsplit(None, 1)[-1]
                if "libembree4" in os.path.basename(name):
                    return name
    except OSError:
        pass
    return None


def first_hits(scene, origins, directions, limit=UNBOUNDED, local: bool = False):
    """(triangle or -1, (u, v), distance or inf) of the first hit of each ray from ``origins`` along unit
    ``directions`` (centred coordinates; with ``local``, in the ``RayScene``'s frame), at most ``limit`` (a
    scalar or one per ray) long, in blocks on every core (``in_threads``): the projection's rays and
    thickness's."""
    n = len(origins)
    origins = np.asarray(origins, np.float32) if local else scene.local(origins)
    directions = np.array(directions, np.float32)
    limit = np.array(np.broadcast_to(np.asarray(limit, np.float64), (n,)))
    face, uv, distance = np.empty(n, np.int64), np.empty((n, 2)), np.empty(n)

    def block(rows):
        res = scene.run_local(origins[rows], np.ascontiguousarray(directions[rows]), dists=limit[rows], output=1)
        face[rows] = res["primID"]
        uv[rows, 0], uv[rows, 1] = res["u"], res["v"]
        distance[rows] = np.where(face[rows] >= 0, res["tfar"], np.inf)

    in_threads(n, block)
    return face, uv, distance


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
