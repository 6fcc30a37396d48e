"""The CUDA backend against the CPU path, stage by stage, on the issue's workloads (one command on a GPU
machine):

    python benchmarks/gpu.py [--assets ../shared/assets] [--runs 2] [--only bunny,igea] [--profile]
        [--profile-dir DIR] [--cpu-signs] [--no-cpu raytrace]

For each workload, a bake through ``compute_ao`` with ``device="cpu"`` and with ``device="cuda"`` on the same
machine: the stages' seconds (load, uv, samples, sdf, ao), the SDF stage split into the band's closest
points and the winding-number signs, and how far the AO of the two paths lies apart.  A small bake first
compiles the CUDA kernels (CuPy caches them on disk), so the figures exclude compilation.  ``--profile``
adds the CUDA run's own cProfile (the functions of the most cumulative time, beyond the timed one).

igea at 8192^2 is baked on a given layout: ``igea_uv.glb`` in the assets folder (igea.ply with xatlas's
layout, as ``aobake bake igea.ply out.glb --texture 8192`` makes it), else igea.ply with the layout made
in the run (the uv stage, outside the aim).
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import os
import platform
import pstats
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aobake.core.settings import DEFAULTS  # noqa: E402
from aobake.fields.exact import ExactSdf  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.pipeline import compute_ao  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SPENT: dict[str, float] = {}


@contextlib.contextmanager
def timed_methods():
    """Time ExactSdf's band distances and signs (the two halves of the grid's values)."""
    originals = {name: getattr(ExactSdf, name) for name in ("unsigned_band", "winding_number")}

    depth = {name: 0 for name in originals}

    def wrap(name, method):
        def timed(self, *args, **kwargs):  # (the outermost call only: unsigned_band calls itself once sorted)
            depth[name] += 1
            start = time.perf_counter()
            try:
                return method(self, *args, **kwargs)
            finally:
                depth[name] -= 1
                if depth[name] == 0:
                    SPENT[name] = SPENT.get(name, 0.0) + time.perf_counter() - start
        return timed
    for name, method in originals.items():
        setattr(ExactSdf, name, wrap(name, method))
    try:
        yield
    finally:
        for name, method in originals.items():
            setattr(ExactSdf, name, method)


def bunny_1m(assets: Path):
    """The 1.1M-triangle bunny: the corpus's derived file, or the same two midpoint subdivisions of
    stanford-bunny.obj (MANIFEST.md) where only that travelled."""
    derived = assets / "derived" / "stanford-bunny_subdiv2_1.1M.ply"
    if derived.exists():
        return load_scene(derived)
    import trimesh

    mesh = trimesh.load(assets / "stanford-bunny.obj", process=False, force="mesh")
    v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    v, f = trimesh.remesh.subdivide(v, f)
    out = Path(os.environ.get("TMPDIR", "/tmp")) / "bunny_1m.ply"
    trimesh.Trimesh(v, f, process=True).export(out)
    return load_scene(out)


def decimated(scene, faces: int = 5000) -> Path:
    """The high-to-low pair's low mesh: ``scene`` decimated to about ``faces`` triangles (as
    benchmarks/high_to_low.py makes it), as a PLY."""
    import fast_simplification
    import trimesh

    v, f = fast_simplification.simplify(np.array(scene.vertices), np.array(scene.faces), 1 - faces / len(scene.faces))
    out = Path(os.environ.get("TMPDIR", "/tmp")) / "bunny_low.ply"
    trimesh.Trimesh(v, f, process=False).export(out)
    return out


def run(scene, changes: dict, runs: int, high=None, profile=False, cpu=True, dump=None):
    rows = {}
    for device in ("cpu", "cuda") if cpu else ("cuda",):
        best = None
        for _ in range(runs):
            SPENT.clear()
            start = time.perf_counter()
            baked = compute_ao(scene, DEFAULTS.replace(device=device, **changes), high=high)
            total = time.perf_counter() - start
            figures = dict(baked.report.timings, total=total, band=SPENT.get("unsigned_band", 0.0),
                           signs=SPENT.get("winding_number", 0.0))
            if best is None or total < best[0]["total"]:
                best = (figures, baked)
        rows[device] = best
    if profile:
        profiler = cProfile.Profile()
        profiler.runcall(compute_ao, scene, DEFAULTS.replace(device="cuda", **changes), high=high)
        if dump is not None:
            profiler.dump_stats(str(dump))
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(28)
        print("\n".join(line for line in text.getvalue().splitlines() if line.strip())[-6000:], flush=True)
    return rows


def igea(assets: Path):
    """igea with its layout given (``igea_uv.glb``) where that travelled, else igea.ply."""
    given = assets / "igea_uv.glb"
    return load_scene(given if given.exists() else assets / "igea.ply")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--only", default="", help="comma-separated words: the workloads whose label has one")
    parser.add_argument("--profile", action="store_true", help="print each CUDA run's cProfile too")
    parser.add_argument("--profile-dir", type=Path, help="and write each one there, as WORKLOAD.prof (pstats)")
    parser.add_argument("--no-cpu", default="", help="comma-separated words: the workloads run on the GPU alone")
    parser.add_argument("--cpu-signs", action="store_true", help="the CUDA runs' winding numbers by libigl, on the CPU")
    args = parser.parse_args()
    import cupy

    from aobake.backends.cuda import CudaBackend

    if args.cpu_signs:
        CudaBackend.winding = None
    props = cupy.cuda.runtime.getDeviceProperties(0)
    print(f"GPU: {props['name'].decode()}, CPU: {platform.processor() or platform.machine()} x {os.cpu_count()}, "
          f"CuPy {cupy.__version__}", flush=True)
    truck = load_scene(args.assets / "CesiumMilkTruck.glb")
    start = time.perf_counter()
    compute_ao(ROOT / "samples" / "blocks.glb", DEFAULTS.replace(device="cuda", texture=64))
    compute_ao(ROOT / "samples" / "blocks.glb", DEFAULTS.replace(device="cuda", method="cones"))
    compute_ao(truck, DEFAULTS.replace(device="cuda", texture=256))  # (hidden samples, seams: cupyx's solver)
    print(f"warm-up (kernel compilation, first CUDA context): {time.perf_counter() - start:.1f} s", flush=True)
    bunny = bunny_1m(args.assets)
    work = [("truck 4096^2 calcAO", truck, {"texture": 4096}),
            ("bunny 1.1M per vertex", bunny, {}),
            ("truck 2048^2 cones", truck, {"texture": 2048, "method": "cones"}),
            ("truck 2048^2 raytrace 256", truck, {"texture": 2048, "method": "raytrace", "rays": 256}),
            ("truck per vertex cones", truck, {"method": "cones"}),
            ("bunny 1.1M -> 5k 4096^2", lambda: load_scene(decimated(bunny)), {"texture": 4096}),
            ("igea 8192^2 calcAO", lambda: igea(args.assets), {"texture": 8192})]
    stages = ("uv", "samples", "sdf", "band", "signs", "ao", "total")
    print(f"{'workload':26s} {'device':6s} " + " ".join(f"{s:>8s}" for s in stages) + "   max|dAO|  mean|dAO|",
          flush=True)
    with timed_methods():
        for label, scene, changes in work:
            if args.only and not any(word in label for word in args.only.split(",")):
                continue
            high = [bunny.source] if "->" in label else None
            try:  # (one workload failing leaves the others' figures)
                scene = scene() if callable(scene) else scene
                cpu_too = not (args.no_cpu and any(word in label for word in args.no_cpu.split(",")))
                dump = args.profile_dir / (label.replace(" ", "_").replace("^", "").replace(">", "") + ".prof") \
                    if args.profile_dir else None
                rows = run(scene, changes, args.runs, high, args.profile or dump is not None, cpu_too, dump)
            except Exception:
                print(f"{label}: failed", flush=True)
                traceback.print_exc()
                continue
            if "cpu" not in rows:
                figures = rows["cuda"][0]
                print(f"{label:26s} {'cuda':6s} " + " ".join(f"{figures.get(s, 0.0):8.3f}" for s in stages), flush=True)
                continue
            cpu, gpu = rows["cpu"][1], rows["cuda"][1]
            if cpu.images:
                diff = np.concatenate([np.abs(a.values - b.values).ravel() for a, b in zip(cpu.images, gpu.images)])
            else:
                diff = np.abs(cpu.vertex_ao - gpu.vertex_ao)
            for device in ("cpu", "cuda"):
                figures = rows[device][0]
                tail = f"   {diff.max():.2e}   {diff.mean():.2e}" if device == "cuda" else ""
                print(f"{label:26s} {device:6s} " + " ".join(f"{figures.get(s, 0.0):8.3f}" for s in stages) + tail,
                      flush=True)
            c, g = rows["cpu"][0], rows["cuda"][0]
            print(f"{'':26s} sdf+ao: cpu {c['sdf'] + c['ao']:.3f} s, cuda {g['sdf'] + g['ao']:.3f} s "
                  f"({(c['sdf'] + c['ao']) / max(g['sdf'] + g['ao'], 1e-9):.1f}x)", flush=True)


if __name__ == "__main__":
    main()
