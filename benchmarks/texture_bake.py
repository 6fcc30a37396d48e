"""Texture bakes: whole-process wall time and peak memory, against Embree ray-traced AO (a benchmark, not a test).

    python benchmarks/texture_bake.py [--sizes 1024 2048] [--rays 64] [--assets ../shared/assets]

For each workload and texture size, in a fresh process each:

- ``aobake bake IN OUT.glb --texture N``: the whole tool (load, UV choice or
  xatlas, texel sampling, sparse SDF grid, calcAO, padding, PNG, glTF).
- the peer: Embree (embreex, ``aobake.raytrace``) with ``--rays`` cosine-weighted occlusion rays of
  length R per texel sample, on the very same texels (aobake's load, UV and
  texel stages, then rays instead of the SDF; padding and PNG encoding as
  aobake), as design-notes.md measured it.  It prints its mean |AO| gap to
  aobake's values on the same samples, which is bias plus Monte Carlo noise.

Prints wall seconds and peak resident MiB (wait4's rusage) of each, and the ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.study import run_process  # noqa: E402
WORKLOADS = ["CesiumMilkTruck.glb", "stanford-bunny.obj"]


def peer(path: Path, size: int, rays: int) -> dict:
    """Embree AO on aobake's texels of ``path`` at ``size``; returns timings and agreement."""
    from aobake.image import encode_png
    from aobake.load import load_scene
    from aobake.pipeline import resolve_radius
    from aobake.raytrace import raytrace_ao
    from aobake.samples import vertex_samples
    from aobake.settings import DEFAULTS
    from aobake.texels import ao_images, texel_samples
    from aobake.uv import plan_uvs

    settings = DEFAULTS.replace(texture=size)
    t0 = time.perf_counter()
    scene = load_scene(path)
    plan = plan_uvs(scene, settings)
    texels = texel_samples(scene, plan, vertex_samples(scene).normals)
    t_texels = time.perf_counter() - t0
    radius = resolve_radius(settings, scene)
    s = texels.samples
    ao = raytrace_ao(scene.vertices, scene.faces, s.points, s.normals, radius, rays, active=s.active).ao
    images = ao_images(texels, ao, plan, settings.texture_padding)
    for image in images:
        encode_png(image.values)
    wall = time.perf_counter() - t0
    # Agreement with calcAO on the same samples (not timed).
    from aobake.study import evaluate

    on = s.active
    ours = evaluate(scene, s, settings, radius)  # the default bake's own sdf and ao stages
    return {"wall": wall, "texels_stage": t_texels, "samples": int(len(s.points)), "rays": rays,
            "mean_gap": float(np.abs(ours - ao)[on].mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048])
    ap.add_argument("--rays", type=int, default=64)
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--peer", nargs=2, metavar=("FILE", "SIZE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peer:
        print(json.dumps(peer(Path(args.peer[0]), int(args.peer[1]), args.rays)))
        return
    exe = shutil.which("aobake") or str(Path(sys.executable).parent / "aobake")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; one run each, fresh process")
    print(f"{'workload':22s} {'size':>5s} {'samples':>9s} {'aobake s':>9s} {'MiB':>6s} {'uv s':>6s} "
          f"{'Embree s':>9s} {'MiB':>6s} {'ratio':>6s} {'|gap|':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in WORKLOADS:
            for size in args.sizes:
                report = Path(tmp) / "r.json"
                cmd = [exe, "bake", str(args.assets / name), str(Path(tmp) / "out.glb"), "--texture", str(size),
                       "--report", str(report), "-q"]
                wall, peak = measure(cmd)
                data = json.loads(report.read_text())
                cmd = [sys.executable, __file__, "--peer", str(args.assets / name), str(size), "--rays",
                       str(args.rays)]
                peer_wall, peer_peak, out = measure(cmd, capture=True)
                p = json.loads(out)
                print(f"{name:22s} {size:5d} {data['counts']['samples']:9,d} {wall:9.2f} {peak:6.0f} "
                      f"{data['timings']['uv']:6.2f} {peer_wall:9.2f} {peer_peak:6.0f} {peer_wall / wall:6.2f} "
                      f"{p['mean_gap']:6.3f}", flush=True)


def measure(cmd: list[str], capture: bool = False):
    """(wall seconds, peak MiB[, stdout]) of one fresh process started from this small one."""
    wall, peak, out = run_process(cmd, capture)
    return (wall, peak, out) if capture else (wall, peak)


if __name__ == "__main__":
    main()
