"""Where a texture bake's AO stage spends its time, part by part, on the CPU's path and the GPU's (one
command on a GPU machine, after ``benchmarks/gpu_bundle.py``):

    python benchmarks/gpu_ao_parts.py [--assets .gpu/assets] [--only igea] [--runs 2]

For each workload the samples and the field are made once (the GPU's field, so both paths read the same
grid), then each part of ``estimators.stage`` and the images is timed on either path, best of ``--runs``
(and of the GPU's time, its kernels' own: CUDA events around each of our launches; cupyx's solver not):
the screen that picks the hidden samples' candidates (the grid's first read), the ray along each
candidate's normal (Embree / ``GpuRays.hidden``), the hidden samples' rays (``traced``), calcAO through the
grid (numba / the ``march`` kernel), and the images (texel means, dilation, the seams' stitch: scipy's
solve / cupyx's).  The rest of the AO stage is what ``benchmarks/gpu.py``'s "ao" adds beyond these.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aobake.backends.cuda import CudaBackend, GpuRays  # noqa: E402
from aobake.core.settings import DEFAULTS  # noqa: E402
from aobake.estimators.calcao import calc_ao  # noqa: E402
from aobake.estimators.raytrace import lift_directions  # noqa: E402
from aobake.estimators.stage import POINT_STEP, TEXEL_HIDDEN_RAYS, EmbreeRays  # noqa: E402
from aobake.geometry.taps import tap_heights  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.pipeline import resolve_radius  # noqa: E402
from aobake.sampling.texels import ao_images, texel_samples  # noqa: E402
from aobake.sampling.uv import plan_uvs  # noqa: E402
from aobake.sampling.vertices import vertex_samples  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


KERNELS: list[float] = []  # seconds of each launch of ``cuda_kernels._launch`` while ``timed_kernels`` is on


@contextlib.contextmanager
def timed_kernels():
    """Each launch of our kernels timed with CUDA events (into ``KERNELS``), waited for."""
    import cupy

    from aobake.backends import cuda_kernels

    launch = cuda_kernels._launch

    def timed(name, count, *args):
        begin, end = cupy.cuda.Event(), cupy.cuda.Event()
        begin.record()
        launch(name, count, *args)
        end.record()
        end.synchronize()
        KERNELS.append(cupy.cuda.get_elapsed_time(begin, end) / 1000)
    cuda_kernels._launch = timed
    try:
        yield
    finally:
        cuda_kernels._launch = launch


def best(runs: int, work):
    """(the least seconds of ``runs`` calls of ``work``, its last answer); ``KERNELS`` holds the kernels'
    seconds of the last call."""
    seconds, answer = [], None
    for _ in range(runs):
        KERNELS.clear()
        start = time.perf_counter()
        answer = work()
        seconds.append(time.perf_counter() - start)
    return min(seconds), answer


def parts(scene, size: int, runs: int) -> list[tuple[str, float, float, float, str]]:
    settings = DEFAULTS.replace(texture=size, device="cuda")
    radius = resolve_radius(settings, scene)
    plan = plan_uvs(scene, settings)
    texels = texel_samples(scene, plan, vertex_samples(scene).normals, settings.supersample)
    samples = texels.samples
    occlusion = CudaBackend().build_field(scene, samples, radius, settings)
    if occlusion.normals is not None:
        samples = dataclasses.replace(samples, normals=occlusion.normals)
    first = float(tap_heights(radius, settings.taps)[0])
    cpu, gpu = EmbreeRays(occlusion), GpuRays(occlusion.vertices, occlusion.occluders)
    rows = []
    t_cpu, screened = best(runs, lambda: cpu.screen(occlusion.field, samples, first))
    t_gpu, _ = best(runs, lambda: gpu.screen(occlusion.field, samples, first))
    k_gpu = sum(KERNELS)
    rows.append(("screen", t_cpu, t_gpu, k_gpu, f"{int(screened.sum()):,} of {len(screened):,} samples"))
    t_cpu, hidden = best(runs, lambda: cpu.hidden(samples.points, samples.normals, screened, radius, first))
    t_gpu, found = best(runs, lambda: gpu.hidden(samples.points, samples.normals, screened, radius, first))
    k_gpu = sum(KERNELS)
    rows.append(("hidden", t_cpu, t_gpu, k_gpu, f"{len(hidden):,} hidden (GPU {len(found):,})"))
    lift = lift_directions(samples, hidden)
    args = (samples.points[hidden], samples.normals[hidden], radius, TEXEL_HIDDEN_RAYS, lift, POINT_STEP * radius,
            False)
    t_cpu, _ = best(runs, lambda: cpu.traced(*args))
    t_gpu, _ = best(runs, lambda: gpu.traced(*args))
    k_gpu = sum(KERNELS)
    rows.append(("traced", t_cpu, t_gpu, k_gpu, f"{TEXEL_HIDDEN_RAYS} rays each"))
    active = samples.active.copy()
    active[hidden] = False
    march = CudaBackend().estimator("calcao").inner.march

    def calcao(kernel):
        return calc_ao(occlusion.field, samples.points, samples.normals, radius, taps=settings.taps,
                       falloff=settings.falloff, strength=settings.strength, active=active, march=kernel).ao
    t_cpu, ao = best(runs, lambda: calcao(None))
    t_gpu, _ = best(runs, lambda: calcao(march))
    k_gpu = sum(KERNELS)
    rows.append(("calcao", t_cpu, t_gpu, k_gpu, f"{int(active.sum()):,} samples"))
    solve = CudaBackend.seam_solve
    t_cpu, _ = best(runs, lambda: ao_images(texels, ao, plan, settings.texture_padding))
    t_gpu, _ = best(runs, lambda: ao_images(texels, ao, plan, settings.texture_padding, solve))
    k_gpu = sum(KERNELS)
    rows.append(("images", t_cpu, t_gpu, k_gpu, f"{len(texels.seams.image):,} seam points" if texels.seams else ""))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    parser.add_argument("--only", default="", help="comma-separated words: the workloads whose label has one")
    parser.add_argument("--runs", type=int, default=2)
    args = parser.parse_args()
    igea = args.assets / "igea_uv.glb"
    work = [("truck 4096^2", lambda: load_scene(args.assets / "CesiumMilkTruck.glb"), 4096),
            ("igea 8192^2", lambda: load_scene(igea if igea.exists() else args.assets / "igea.ply"), 8192)]
    for label, scene, size in work:
        if args.only and not any(word in label for word in args.only.split(",")):
            continue
        print(f"{label}: part        cpu s    gpu s  kernels", flush=True)
        with timed_kernels():
            for name, t_cpu, t_gpu, kernels, note in parts(scene(), size, args.runs):
                print(f"{label}: {name:8s} {t_cpu:8.3f} {t_gpu:8.3f} {kernels:8.3f}   {note}", flush=True)


if __name__ == "__main__":
    main()
