"""The component measurements behind the speed work (a benchmark, not a test): each choice against the
alternative it replaced, on the same inputs, in one process.

    python benchmarks/components.py                 # distances, signs; xatlas on the 69k bunny
    python benchmarks/components.py --igea          # also xatlas on igea.ply whole (about 3 minutes)

1. Grid-node distances: libigl's unbounded AABB search against fcpw's search bounded by the taps' reach
   (``ExactSdf.band``), on the very nodes a default bake computes; the largest difference within the bound.
2. The sign: the fast winding number at libigl's default accuracy against ``ExactSdf.sign`` (the cheap
   expansion, re-evaluated near 1/2), on the same nodes: seconds and how many signs differ.
3. xatlas: one mesh against compact chunks of ``uv.CHUNK_FACES`` faces, at 4096^2: seconds, atlas size,
   utilization.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.load import load_scene  # noqa: E402
from aobake.pipeline import resolve_radius  # noqa: E402
from aobake.samples import vertex_samples  # noqa: E402
from aobake.sdf import ExactSdf, build_field  # noqa: E402
from aobake.settings import DEFAULTS  # noqa: E402

FIELD_WORKLOADS = [("stanford-bunny.obj", None), ("derived/stanford-bunny_subdiv2_1.1M.ply", None),
                   ("CesiumMilkTruck.glb", 2048)]


def grid_nodes(scene, size):
    """The node positions (local) and the bound a default bake's grid computes, captured from ``band``."""
    settings = DEFAULTS.replace(texture=size)
    samples = vertex_samples(scene)
    if size:
        from aobake.texels import texel_samples
        from aobake.uv import plan_uvs

        samples = texel_samples(scene, plan_uvs(scene, settings), samples.normals).samples
    captured = []
    original = ExactSdf.band

    def spy(self, points, limit):
        captured.append((np.array(points), limit))
        return original(self, points, limit)

    ExactSdf.band = spy
    try:
        occlusion = build_field(scene, samples, resolve_radius(settings, scene), settings)
    finally:
        ExactSdf.band = original
    points, limit = max(captured, key=lambda c: len(c[0]))
    return occlusion.exact, np.ascontiguousarray(points), limit


def fields(assets: Path) -> None:
    print("distance searches (query seconds; tree builds in brackets), then the sign at full accuracy and as baked")
    print(f"{'workload':44s} {'nodes':>8s} {'libigl s':>14s} {'fcpw s':>13s} {'ratio':>6s} {'max |diff|':>10s} "
          f"{'sign@2 s':>9s} {'sign s':>7s} {'differ':>6s}")
    for name, size in FIELD_WORKLOADS:
        scene = load_scene(assets / name)
        exact, nodes, limit = grid_nodes(scene, size)
        t = time.perf_counter()
        tree = exact.tree()
        t_igl_build = time.perf_counter() - t
        t = time.perf_counter()
        d2, _, _ = tree.squared_distance(exact.vertices, exact.faces, nodes)
        t_igl = time.perf_counter() - t
        exact._fcpw = None
        t = time.perf_counter()
        exact._closest_points()
        t_fcpw_build = time.perf_counter() - t
        t = time.perf_counter()
        bounded = np.abs(exact.band(nodes, limit))
        t_fcpw = time.perf_counter() - t
        t = time.perf_counter()
        exact.sign(nodes)
        t_sign = time.perf_counter() - t
        t_fcpw -= t_sign  # band includes the sign; compare the distance searches alone
        t = time.perf_counter()
        full = np.where(np.abs(exact.winding.winding_number(nodes)) > 0.5, -1.0, 1.0)
        t_full = time.perf_counter() - t
        differ = int((exact.sign(nodes) != full).sum())
        unbounded = np.sqrt(d2)
        inside = unbounded < limit
        label = name + (f" @{size}^2" if size else "")
        print(f"{label:44s} {len(nodes):8,d} {t_igl:6.2f} [{t_igl_build:5.2f}] {t_fcpw:5.2f} [{t_fcpw_build:5.2f}] "
              f"{t_igl / max(t_fcpw, 1e-9):6.2f} "
              f"{np.abs(bounded - unbounded)[inside].max():10.2e} {t_full:9.2f} {t_sign:7.2f} {differ:6d}",
              flush=True)


def layouts(assets: Path, names: list[str]) -> None:
    import xatlas

    from aobake.uv import CHUNK_FACES, compact_chunks

    print(f"{'layout (4096^2)':24s} {'chunks':>6s} {'seconds':>8s} {'atlas':>11s} {'utilization':>11s}")
    for name in names:
        scene = load_scene(assets / name)
        position = ((scene.vertices - scene.bounds[0]) * 1000 / scene.diagonal).astype(np.float32)
        for leaf in (len(scene.faces), CHUNK_FACES):
            chunks = compact_chunks(position, scene.faces, leaf)
            t = time.perf_counter()
            atlas = xatlas.Atlas()
            for ids in chunks:
                used, local = np.unique(scene.faces[ids], return_inverse=True)
                atlas.add_mesh(position[used], local.reshape(-1, 3).astype(np.uint32))
            pack = xatlas.PackOptions()
            pack.resolution, pack.padding, pack.bilinear = 4096, 32, True
            atlas.generate(xatlas.ChartOptions(), pack)
            print(f"{name:24s} {len(chunks):6d} {time.perf_counter() - t:8.1f} {atlas.width:5d}x{atlas.height:<5d} "
                  f"{atlas.utilization:11.3f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--igea", action="store_true", help="also xatlas on igea.ply whole (about 3 minutes)")
    args = ap.parse_args()
    fields(args.assets)
    layouts(args.assets, ["stanford-bunny.obj"] + (["igea.ply"] if args.igea else []))


if __name__ == "__main__":
    main()
