"""The CUDA backend (``--device cuda``; the extra ``aobake[cuda]``, CuPy): the band's closest points,
calcAO and the cones through the grid, ``raytrace``'s rays, the samples a field can't see (their screen,
their normal rays, their AO rays: ``GpuRays``) and the seams' stitch (``gpu_seam_solve``), on an NVIDIA GPU
(``cuda_kernels``).

What runs where (the rest is the CPU backend's, shared code, so every rule of a bake holds alike): the
grid's cells and node keys and the texture stages (rasterising, texel means, dilation, the stitch's system)
stay on the CPU, and so do the features ``CudaBackend.on_cpu`` names (the least-squares vertex fit, bent
normals with calcAO and the ray tracer, thickness, the cones' fit to rays), which a bake says on one line;
the winding-number signs run on the GPU (``GpuWinding``; libigl's on the CPU with ``CudaBackend.winding``
None).  Without the hidden samples, results equal the CPU path's within float32 rounding of the band
distances (fcpw's are float32 too); the estimators' arithmetic is the CPU kernels' (float64, no fused
multiply-adds).  The hidden samples' rays are the CPU's rays (the same hash of the sample's key), but their
triangle test is float32 Moller-Trumbore, not Embree's: a ray that grazes an edge may be counted otherwise
(docs/performance.md, "Issue 44").
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from aobake.core import registry
from aobake.core.errors import ResourceError
from aobake.estimators.base import AoResult, unit_or, wants
from aobake.estimators.raytrace import lift_directions
from aobake.fields.build import build_field
from aobake.geometry.bounds import row_bounds
from aobake.geometry.rays import NEAR, OFFSET

INSTALL = "pip install 'aobake[cuda]' (CuPy for CUDA 12; with a CUDA 13 driver: pip install cupy-cuda13x)"


def cuda_unavailable() -> str | None:
    """Why the GPU path can't run here (CuPy missing, no GPU, a driver too old), or None."""
    try:
        import cupy
    except ImportError:
        return f"CuPy is not installed: {INSTALL}"
    try:
        count = cupy.cuda.runtime.getDeviceCount()
    except Exception as exc:  # CUDARuntimeError without a driver, ImportError of a missing libcuda
        return f"no usable CUDA device ({type(exc).__name__}: {exc})"
    return None if count else "CuPy found no CUDA GPU"


def card_sized(function):
    """``function``, with the GPU running out of memory turned into a clear ``ResourceError`` (the kernels
    work in chunks; what must fit at once is the mesh's BVH, the grid and the samples' points)."""
    @functools.wraps(function)
    def checked(*args, **kwargs):
        import cupy

        try:
            return function(*args, **kwargs)
        except cupy.cuda.memory.OutOfMemoryError as error:
            free, total = cupy.cuda.runtime.memGetInfo()
            raise ResourceError(f"the GPU ran out of memory ({error}; {free / 2**30:.1f} of {total / 2**30:.1f} GiB "
                                f"free): bake with --device cpu, or a smaller --texture") from None
    return checked


def gpu_closest(vertices, faces):
    from aobake.backends.cuda_kernels import GpuClosest

    return GpuClosest(vertices, faces) if len(faces) else None


def gpu_winding(vertices, faces):
    from aobake.backends.cuda_kernels import GpuWinding

    return GpuWinding(vertices, faces)


def gpu_seam_solve(c, x0: np.ndarray) -> np.ndarray:
    """``sampling.seams.least_squares`` on the GPU (cupyx's sparse matrices and conjugate gradients, the same
    system, preconditioner and stop)."""
    import inspect

    import cupy as cp
    import cupyx.scipy.sparse as sparse
    import cupyx.scipy.sparse.linalg as linalg

    from aobake.sampling.seams import CG_STEPS, CG_TOLERANCE, MU

    a = sparse.csr_matrix(c)
    system = (a.T @ a + MU * MU * sparse.identity(c.shape[1], format="csr")).tocsr()
    jacobi = sparse.diags(1.0 / system.diagonal())
    start = cp.asarray(x0)
    stop = "rtol" if "rtol" in inspect.signature(linalg.cg).parameters else "tol"  # (CuPy's name for it)
    x, _ = linalg.cg(system, MU * MU * start, x0=start, maxiter=CG_STEPS, M=jacobi, **{stop: CG_TOLERANCE})
    return cp.asnumpy(x)


class CudaBackend:
    name = "cuda"
    seam_solve = staticmethod(card_sized(gpu_seam_solve))  # the seams' stitch: its solve on the GPU
    # What builds the field's winding numbers: ``GpuWinding`` (its tree is built on the GPU, where libigl's
    # build on the CPU was most of the 1.1M bunny's sdf stage); None: libigl's, on the CPU
    # (benchmarks/gpu.py --cpu-signs measures the difference).
    winding = staticmethod(gpu_winding)

    def unavailable(self) -> str | None:
        return cuda_unavailable()

    @card_sized
    def build_field(self, scene, samples, radius: float, settings):
        occlusion = build_field(scene, samples, radius, settings, closest=gpu_closest, winding=self.winding)
        return dataclasses.replace(occlusion, tracer=GpuRays(occlusion.vertices, occlusion.occluders))

    def on_cpu(self, settings, least_squares: bool) -> tuple[str, ...]:
        """The features of a bake with ``settings`` whose work stays on the CPU (the module's list; what every
        bake does on the CPU, the grid's cells and the texture stages, goes unsaid)."""
        estimator = registry.METHODS[settings.method].estimator
        return tuple(name for name, there in (
            ("the least-squares vertex fit", least_squares),
            ("the bent normals", wants(settings, "bent-normal") and estimator in ("calcao", "raytrace")),
            ("the thickness", wants(settings, "thickness")),
            ("the cones' fit to rays", estimator == "cones" and bool(settings.fit_rays))) if there)

    def estimator(self, name: str):
        from aobake.backends import cuda_kernels

        if name == "raytrace":
            return GpuRayTraced()
        kernels = {"calcao": {"march": cuda_kernels.march}, "cones": {"trace": cuda_kernels.trace}}
        return CardSized(registry.load(registry.ESTIMATORS, name)(**kernels.get(name, {})))


class GpuRays:
    """The samples a field can't see, found and ray traced on the GPU (``Occlusion.tracer``; the CPU's is
    ``estimators.stage.EmbreeRays``): the screen's first read through the grid (``cuda_kernels.screen``), one
    ray along each candidate's normal to the first face it meets, and ``rays`` rays at each hidden sample,
    drawn from the hash of its key that the CPU's are drawn from (``point_uniforms``), so the two agree
    within float32 rounding and both sides of a UV seam get the same rays.  The occluders' linear BVH is
    built on first use (a bake whose samples are all seen builds none)."""

    def __init__(self, vertices, faces):
        self.vertices, self.faces = vertices, faces
        self._bvh = None

    def bvh(self):
        """(the centre, the ``GpuClosest`` of the occluders about it)."""
        from aobake.backends.cuda_kernels import GpuClosest

        if self._bvh is None:
            center = row_bounds(self.vertices).mean(axis=0)
            self._bvh = (center, GpuClosest(self.vertices - center, self.faces))
        return self._bvh

    @card_sized
    def screen(self, field, samples, first: float) -> np.ndarray:
        from aobake.backends import cuda_kernels
        from aobake.estimators.stage import SCREEN, _candidates
        from aobake.fields.grid import SdfGrid

        grid = getattr(field, "main", field)  # (a GridPair: its main grid here, its extra cells on the CPU)
        if not isinstance(grid, SdfGrid) or not samples.active.any():
            return _candidates(field, samples, first)
        lookup = grid.lookup if grid.lookup is not None else np.zeros(0, np.int32)
        code = cuda_kernels.screen(samples.points, samples.normals, samples.active, first, SCREEN * first,
                                   grid.center, grid.origin, grid.cell, np.asarray(grid.shape, np.int64), grid.cells,
                                   lookup, grid.corners, grid.values)
        out = code != 0
        if grid is not field and (code == 2).any():  # read where the main grid holds no cell: the extra grid's
            missed = np.flatnonzero(code == 2)
            taps = samples.points[missed] + first * samples.normals[missed]
            out[missed] = ~(field.read(taps) >= SCREEN * first)
        return out

    @card_sized
    def hidden(self, points, normals, candidates, radius: float, first: float) -> np.ndarray:
        rows = np.flatnonzero(candidates)
        if not len(rows) or not len(self.faces):
            return rows
        center, bvh = self.bvh()  # (the points and normals the screen left on the card)
        return rows[bvh.hidden(points, normals, rows, OFFSET * radius, first, center)]

    @card_sized
    def traced(self, points, normals, radius: float, rays: int, lift, keys, bent: bool) -> AoResult:
        ao = np.ones(len(points))
        bents = np.array(normals, np.float64) if bent else None
        if len(self.faces) and len(points):
            center, bvh = self.bvh()
            answer = bvh.visible(points - center, normals, np.arange(len(points)), radius, rays, OFFSET,
                                 lifts=lift, near=NEAR, keys=np.asarray(keys, np.int64), bent=bent)
            if bent:
                ao, sums = answer
                bents = unit_or(sums, bents)
            else:
                ao = answer
        return AoResult(ao=ao, evaluations=int(len(points) * rays), stopped=0, bent=bents)


class CardSized:
    """An estimator whose GPU work (its kernels, and the field's trees that taps wait for, built in threads
    of their own) turns the GPU running out of memory into a clear ``ResourceError`` (``card_sized``)."""

    def __init__(self, inner):
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __call__(self, *args, **kwargs):
        return card_sized(self.inner.__call__)(*args, **kwargs)


class GpuRayTraced:
    """The estimator "raytrace" on the GPU: ``settings.rays`` cosine-weighted rays per sample (stratified
    as the CPU's, jittered by a counter hash: deterministic) through the linear BVH, lifted off the surface
    as Embree's are (``geometry.rays.OFFSET``, hits from ``NEAR`` on).  Another random sequence than the CPU's: the two agree
    within Monte-Carlo noise."""

    name = "raytrace"
    sees_hidden = True  # its rays see what a field can't (``estimators.stage``)

    def __init__(self):
        self._built = (None, None)  # (the occluders it was built for, (centre, BVH)): the two-sided back pass reuses it

    def _bvh(self, vertices, faces):
        from aobake.backends.cuda_kernels import GpuClosest

        if self._built[0] is not faces:
            center = row_bounds(vertices).mean(axis=0)
            self._built = (faces, (center, GpuClosest(vertices - center, faces)))
        return self._built[1]

    @card_sized
    def __call__(self, occlusion, samples, radius: float, settings) -> AoResult:
        vertices, faces = occlusion.vertices, occlusion.occluders
        ao = np.ones(len(samples.points))
        on = np.flatnonzero(samples.active)
        if len(faces) and len(on):
            center, bvh = self._bvh(vertices, faces)
            ao[on] = bvh.visible(samples.points - center, samples.normals, on, radius, settings.rays, OFFSET,
                                 lifts=lift_directions(samples), near=NEAR)
        return AoResult(ao=ao, evaluations=int(len(on) * settings.rays), stopped=0)
