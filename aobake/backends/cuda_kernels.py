"""The CUDA kernels of the CUDA backend (CuPy raw kernels), importable with numpy and CuPy alone, so the GPU
benchmark runs on a machine that has neither numba nor the geometry libraries.

- ``GpuClosest``: bounded closest-point distances to a triangle mesh (the grid's band), through a linear
  BVH built on the GPU (Karras 2012: Morton codes of the triangles' centroids, one thread per internal
  node, boxes refitted bottom-up) and a stack traversal per query, nearer child first.  float32 on
  centred coordinates, as fcpw's search on the CPU.
- ``GpuWinding``: the winding numbers that sign the field, through the same BVH (a first-order fast
  winding number), the GPU's counterpart of libigl's tree, whose build on the CPU was most of the 1.1M
  bunny's sdf stage (``backends.cuda.CudaBackend.winding``).
- ``GpuClosest.hidden`` and ``GpuClosest.visible``: the AO stage's hidden samples (one ray along the normal
  each, the first face it meets) and their rays (``backends.cuda.GpuRays``); ``screen``: the grid's first
  read that picks which samples may be hidden.
- ``march``: calcAO through a ``SdfGrid`` (``estimators.calcao._march``), and ``trace``: the cones through it
  (``estimators.cones._trace``), in float64, compiled without fused multiply-adds, so every tap's
  arithmetic is the CPU kernels' bit for bit and lands in the cell built for it.

Work is cut into chunks of ``CHUNK`` queries, so a bake of any size fits the card.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CHUNK = 1 << 22  # queries per launch: a 4096^2 map's samples in a few chunks, bounded memory
BLOCK = 128

SOURCE = (Path(__file__).with_name("kernels.cu")).read_text()  # compiled by NVRTC on first use

_MODULE = None
_RESIDENT: dict = {}  # id(host array) -> (a weak reference to it, its device copy): ``resident``'s
RESIDENT = 4  # host arrays kept on the card at once (the samples' points and normals, a back pass's too)


def _kernel(name: str):
    """A compiled kernel of ``SOURCE`` (compiled once per process, without FMA contraction: see the module)."""
    global _MODULE
    import cupy

    if _MODULE is None:
        _MODULE = cupy.RawModule(code=SOURCE, options=("--fmad=false", "-std=c++14"))
    return _MODULE.get_function(name)


def resident(array: np.ndarray):
    """A float64 ``array`` on the card, uploaded once while it lives (weakly referenced: its copy goes with
    it; the ``RESIDENT`` latest): the AO stage's kernels read the samples' points and normals three times
    (the screen, calcAO, the hidden samples' rays), and igea's 32M texels took 0.36 s a crossing.  Another
    array (a temporary, another dtype) is uploaded each time.  What is kept must not change on the host
    (the samples' arrays never do: a stage that turns normals copies them)."""
    import weakref

    import cupy as cp

    if not (isinstance(array, np.ndarray) and array.dtype == np.float64 and array.flags.c_contiguous):
        return cp.asarray(np.ascontiguousarray(array, np.float64))
    key = id(array)
    kept = _RESIDENT.get(key)
    if kept is not None and kept[0]() is array:
        return kept[1]
    while len(_RESIDENT) >= RESIDENT:
        _RESIDENT.pop(next(iter(_RESIDENT)))
    _RESIDENT[key] = (weakref.ref(array, lambda _, key=key, kept=_RESIDENT: kept.pop(key, None)), cp.array(array))
    return _RESIDENT[key][1]


def _launch(name: str, count: int, *args) -> None:
    if count:
        _kernel(name)(((count + BLOCK - 1) // BLOCK,), (BLOCK,), args)


class GpuClosest:
    """A linear BVH of ``faces`` over ``vertices`` (centred) on the GPU: bounded closest-point distances
    (``query``, the interface of ``geometry.closest.ClosestPoints.query``: ``inf`` beyond the bound) and
    ray-traced visibility (``visible``)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import cupy as cp

        tri = cp.asarray(np.asarray(vertices, np.float32)[np.asarray(faces, np.int64)].reshape(-1, 9))
        n = len(tri)
        self.n = n
        self.tri = tri
        corners = tri.reshape(n, 3, 3)
        lo, hi = corners.min(axis=(0, 1)), corners.max(axis=(0, 1))
        inv = float(1.0 / max(float((hi - lo).max()), 1e-30))
        lo = cp.asnumpy(lo)
        key = cp.empty(n, cp.uint64)
        _launch("morton", n, tri, np.int32(n), np.float32(lo[0]), np.float32(lo[1]), np.float32(lo[2]),
                np.float32(inv), key)
        self.order = cp.argsort(key).astype(cp.int64)
        key = key[self.order]
        nodes = 2 * n - 1
        self.left = cp.full(max(n - 1, 1), -1, cp.int32)
        self.right = cp.full(max(n - 1, 1), -1, cp.int32)
        self.parent = cp.full(nodes, -1, cp.int32)
        _launch("hierarchy", n - 1, key, np.int32(n), self.left, self.right, self.parent)
        self.box = cp.zeros(6 * nodes, cp.float32)
        arrived = cp.zeros(max(n - 1, 1), cp.int32)
        _launch("refit", n, tri, self.order, np.int32(n), self.left, self.right, self.parent, arrived, self.box)

    def query(self, points: np.ndarray, limit: float) -> np.ndarray:
        import cupy as cp

        out = np.empty(len(points))
        for start in range(0, len(points), CHUNK):
            q = cp.asarray(np.ascontiguousarray(points[start:start + CHUNK], np.float32))
            d = cp.empty(len(q), cp.float32)
            _launch("closest", len(q), self.tri, self.order, np.int32(self.n), self.left, self.right, self.box,
                    q, np.int32(len(q)), np.float32(limit), d)
            out[start:start + len(q)] = cp.asnumpy(d)
        out[out >= np.float32(limit)] = np.inf  # nothing within the bound (as fcpw's search reports it)
        return out

    def visible(self, points: np.ndarray, normals: np.ndarray, rows: np.ndarray, radius: float, rays: int,
                offset: float, seed: int = 0, lifts: np.ndarray | None = None, near: float = 0.0,
                keys: np.ndarray | None = None, bent: bool = False):
        """(len(rows),) the share of ``rays`` cosine-weighted rays from ``points[rows]`` (centred as the
        vertices, lifted ``offset`` radii along ``lifts``, default the normals) that meet no triangle between
        ``near`` radii and ``radius``.  ``keys``: (len(rows),) int64, each sample's rays drawn from a hash
        of its key and ``seed`` (``estimators.raytrace.point_uniforms``' numbers, bit for bit) instead of its
        row; ``bent``: (the shares, (len(rows), 3) the sums of the escaping directions)."""
        import cupy as cp

        side = int(round(np.sqrt(rays)))
        side = side if side * side == rays else 0
        p, n = cp.asarray(np.ascontiguousarray(points, np.float64)), cp.asarray(np.ascontiguousarray(normals, np.float64))
        lift = n if lifts is None else cp.asarray(np.ascontiguousarray(lifts, np.float64))
        out = np.empty(len(rows))
        sums = np.empty((len(rows), 3)) if bent else None
        none = cp.zeros(3, cp.int64), cp.zeros(3, cp.float64)  # (what the kernel is passed where it reads none)
        chunk = max(1, CHUNK * 16 // max(rays, 1))
        for start in range(0, len(rows), chunk):
            r = cp.asarray(np.asarray(rows[start:start + chunk], np.int64))
            o = cp.empty(len(r))
            c = none[0] if keys is None else cp.asarray(np.ascontiguousarray(keys[start:start + chunk], np.int64))
            b = cp.empty((len(r), 3)) if bent else none[1]
            _launch("visible", len(r), self.tri, self.order, np.int32(self.n), self.left, self.right, self.box, p, n,
                    lift, r, np.int32(len(r)), np.int32(rays), np.int32(side), np.float32(radius), np.float32(offset),
                    np.float32(near), np.uint32(seed), c, np.int32(keys is not None), np.int32(bent), b, o)
            out[start:start + len(r)] = cp.asnumpy(o)
            if bent:
                sums[start:start + len(r)] = cp.asnumpy(b)
        return (out, sums) if bent else out

    def hidden(self, points: np.ndarray, normals: np.ndarray, rows: np.ndarray, offset: float, first: float,
               center=(0.0, 0.0, 0.0)) -> np.ndarray:
        """(len(rows),) bool: the ray from ``points[rows]`` (``center`` where the vertices were centred about)
        lifted ``offset`` along its normal, and along it, meets a back face first, or any face nearer than
        ``first`` (``analysis.hidden.hidden_samples``)."""
        import cupy as cp

        p, n, c = resident(points), resident(normals), cp.asarray(np.asarray(center, np.float64))
        out = np.empty(len(rows), bool)
        for start in range(0, len(rows), CHUNK):
            r = cp.asarray(np.asarray(rows[start:start + CHUNK], np.int64))
            o = cp.empty(len(r), cp.uint8)
            _launch("hidden", len(r), self.tri, self.order, np.int32(self.n), self.left, self.right, self.box, p, n,
                    c, r, np.int32(len(r)), np.float32(offset), np.float32(first), o)
            out[start:start + len(r)] = cp.asnumpy(o).astype(bool)
        return out


BETA = {1.0: 2.0, 2.0: 6.0}  # libigl's accuracy -> the first-order expansion's beta of a like error (GpuWinding)


class GpuWinding(GpuClosest):
    """The generalized winding number of ``faces`` on the GPU, through the same linear BVH: the first-order
    fast winding number (``kernels.cu``'s ``winding``), with the interface of libigl's
    ``FastWindingNumberBVH.winding_number(points, accuracy)`` that ``fields.exact.ExactSdf`` calls.

    ``accuracy`` 1 (ExactSdf's cheap pass) and 2 (its settled values near 1/2) map to beta 2 and 6
    (``BETA``).  Against libigl at accuracy 4, on 25,000 points near and around the surface (a numba port
    of the same expansion): beta 2 errs by at most 0.025 on the truck and 0.075 on stanford-bunny.obj
    (libigl's accuracy 1: 0.55 and 0.15), beta 6 by 0.007 on the bunny (libigl's accuracy 2: 0.004), well
    within ExactSdf's ``SIGN_MARGIN``."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import cupy as cp

        super().__init__(vertices, faces)
        self.moment = cp.zeros(7 * (2 * self.n - 1), cp.float64)
        arrived = cp.zeros(max(self.n - 1, 1), cp.int32)
        _launch("moments", self.n, self.tri, self.order, np.int32(self.n), self.left, self.right, self.parent,
                arrived, self.moment)

    def winding_number(self, points: np.ndarray, accuracy: float = 2.0) -> np.ndarray:
        import cupy as cp

        beta = BETA.get(float(accuracy), 2.0 * float(accuracy))
        out = np.empty(len(points))
        for start in range(0, len(points), CHUNK):
            q = cp.asarray(np.ascontiguousarray(points[start:start + CHUNK], np.float64))
            w = cp.empty(len(q))
            _launch("winding", len(q), self.tri, self.order, np.int32(self.n), self.left, self.right, self.box,
                    self.moment, q, np.int32(len(q)), np.float64(beta), w)
            out[start:start + len(q)] = cp.asnumpy(w)
        return out


_UPLOADED: dict = {}  # the grid last uploaded (its values array, kept alive, and its device copies)


def _grid_arrays(center, origin, cell, shape, cells, lookup, corners, values):
    """The grid's arrays on the device; uploaded once per grid (the cones call per chunk of samples)."""
    key = (id(values), id(corners), len(values))
    if key not in _UPLOADED:
        _UPLOADED.clear()
        _UPLOADED[key] = (values, _upload(center, origin, cell, shape, cells, lookup, corners, values))
    return _UPLOADED[key][1]


def _upload(center, origin, cell, shape, cells, lookup, corners, values):
    import cupy as cp

    head = cp.asarray(np.concatenate([np.asarray(center, np.float64), np.asarray(origin, np.float64), [cell]]))
    lookup = np.asarray(lookup, np.int32)
    return (head, cp.asarray(np.asarray(shape, np.int64)), cp.asarray(np.asarray(cells, np.int64)),
            np.int32(len(cells)), cp.asarray(lookup if len(lookup) else np.zeros(1, np.int32)),
            np.int32(len(lookup)), cp.asarray(np.ascontiguousarray(corners, np.int64)),
            cp.asarray(np.asarray(values, np.float64)))


def march(points, normals, heights, live, center, origin, cell, shape, cells, lookup, corners, values, lift, s,
          falloff, strength, occ, done, missed) -> None:
    """``estimators.calcao._march`` on the GPU: the same arguments, the same results."""
    import cupy as cp

    grid = _grid_arrays(center, origin, cell, shape, cells, lookup, corners, values)
    p, n, h = resident(points), resident(normals), cp.asarray(np.asarray(heights, np.float64))
    for start in range(0, len(live), CHUNK):
        rows = live[start:start + CHUNK]
        m = len(rows)
        o, c, x = cp.empty(m), cp.empty(m, cp.uint8), cp.empty(m, cp.uint8)  # (counts <= 64 taps: a byte back)
        _launch("march", m, p, n, h, np.int32(len(heights)), cp.asarray(rows), np.int32(m), *grid, np.float64(lift),
                np.float64(s), np.float64(falloff), np.float64(strength), o, c, x)
        occ[rows] = cp.asnumpy(o)
        done[start:start + m] = cp.asnumpy(c)
        missed[start:start + m] = cp.asnumpy(x).astype(bool)


def screen(points, normals, active, first: float, bar: float, center, origin, cell, shape, cells, lookup, corners,
           values) -> np.ndarray:
    """(N,) uint8 at the first read ``points + first normals`` through a ``SdfGrid``, for the ``active``
    samples: 1 where it reads less than ``bar``, 2 where it holds no cell there, else 0 (and 0 where not
    active: ``estimators.stage._candidates``' screen, the same arithmetic as ``march``'s first tap).  The mask
    crosses to the card, not the rows."""
    import cupy as cp

    grid = _grid_arrays(center, origin, cell, shape, cells, lookup, corners, values)
    p, n = resident(points), resident(normals)
    on = cp.asarray(np.ascontiguousarray(np.asarray(active, bool)).view(np.uint8))
    out = np.empty(len(active), np.uint8)
    for start in range(0, len(active), CHUNK):
        m = min(CHUNK, len(active) - start)
        o = cp.empty(m, cp.uint8)
        _launch("screen", m, p, n, on, np.int64(start), np.int32(m), np.float64(first), np.float64(bar), *grid, o)
        out[start:start + m] = cp.asnumpy(o)
    return out


def trace(points, dirs, t, scale, center, origin, cell, shape, cells, lookup, corners, values, visible,
          missed) -> None:
    """``estimators.cones._trace`` on the GPU: the same arguments, the same results (within the last bits of
    acos and sqrt)."""
    import cupy as cp

    grid = _grid_arrays(center, origin, cell, shape, cells, lookup, corners, values)
    m, cones = len(points), dirs.shape[0]
    v, x = cp.ones((cones, m)), cp.empty(m, cp.uint8)  # (a missed sample's later cones stay 1, as on the CPU)
    _launch("trace", m, cp.asarray(points), cp.asarray(np.ascontiguousarray(dirs)), np.int32(m), np.int32(cones),
            cp.asarray(np.asarray(t, np.float64)), np.int32(len(t)), cp.asarray(np.ascontiguousarray(scale)),
            *grid, v, x)
    visible[:] = cp.asnumpy(v)
    missed[:] = cp.asnumpy(x).astype(bool)
