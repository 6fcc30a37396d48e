"""The component measurements behind the speed work (a benchmark, not a test): each choice against the
alternative it replaced, on the same inputs, in one process.

    python benchmarks/components.py                 # distances, signs; xatlas on the 69k bunny
    python benchmarks/components.py --igea          # also xatlas on igea.ply whole (about 3 minutes)

1. Grid-node distances: libigl's unbounded AABB search against fcpw's search bounded by the taps' reach
   (``ExactSdf.band``), on the very nodes a default bake computes; the largest difference within the bound.
2. The sign: the fast winding number at libigl's default accuracy against ``ExactSdf.sign`` (the cheap
   expansion, re-evaluated near 1/2), on the same nodes: seconds and how many signs differ.
3. xatlas packing at 2048^2 on the full grid against the half grid (``atlas.HALF_GRID_FACES``): seconds and the
   texels a bake samples.
4. xatlas: one mesh against compact chunks of ``atlas.CHUNK_FACES`` faces, at 4096^2: seconds and the texels a bake
   samples.
5. Auto's choice: on every vertex bake of the study set, the SDF and AO stages through the grid against
   the exact taps (``TapField``), in process, and the cost of one tap against one node that makes both
   equal (``grid.TAP_COST``: auto takes the taps where taps x TAP_COST <= nodes).
6. ``--bands [GLB]``: the texture kernels that scatter into the image (the samples' nearest hits, the UV
   check's counts) in one band of rows (serial) against ``jit.row_bands`` (parallel), on a model's own UV
   layout at 8192^2 (default the truck; benchmarks/gpu_bundle.py makes igea's): median of 5 each.
7. ``--closest``: fcpw's tree split at the longest axis's centre (``geometry.closest``) against its surface
   area heuristic, on the 1.1M bunny: build seconds, and search seconds on the nodes its vertex bake's band
   searches (fresh trees, median of 3).
8. ``--fixed``: issue 40's changes, each against what it replaced, medians of 3 in one process: the artist's
   own texels taken as they are (``existing.own_texels``) against the interpolated UVs' bilinear read (the
   water bottle's 2048^2 bake, its write stage); ``raytrace.keyed_rays`` against its three steps (500k samples x 16 rays); fcpw's
   results read by ``attrgetter`` against a generator (300k points near the bottle); the bottle's ORM copy as PNG
   at zlib level 4 against 6 (seconds and bytes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.io.load import load_scene# noqa: E402
from aobake.pipeline import resolve_radius# noqa: E402
from aobake.sampling.vertices import vertex_samples# noqa: E402
from aobake.sampling.raster import CONSERVATIVE_REACH, rasterize# noqa: E402
from aobake.fields.build import build_field
from aobake.fields.exact import ExactSdf# noqa: E402
from aobake.sampling.atlas import CHUNK_FACES, HALF_GRID_FACES, generate_layout  # noqa: E402
from aobake.core.settings import DEFAULTS# noqa: E402
from aobake.geometry import closest# noqa: E402

FIELD_WORKLOADS = [("stanford-bunny.obj", None), ("derived/stanford-bunny_subdiv2_1.1M.ply", None),
                   ("CesiumMilkTruck.glb", 2048)]


def grid_nodes(scene, size):
    """The node positions (local) and the bound a default bake's grid computes, captured from ``band``."""
    settings = DEFAULTS.replace(texture=size)
    samples = vertex_samples(scene)
    if size:
        from aobake.sampling.texels import texel_samples
        from aobake.sampling.uv import plan_uvs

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
        closest._LAST.clear()  # (the tree the bake built is kept for reuse: time a fresh build)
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
    """xatlas (through ``atlas.generate_layout``) on one mesh against compact chunks, at 4096^2."""
    print(f"{'layout (4096^2)':24s} {'chunk':>8s} {'seconds':>8s} {'covered texels':>15s}")
    for name in names:
        scene = load_scene(assets / name)
        for leaf in (len(scene.faces), CHUNK_FACES):
            t = time.perf_counter()
            made = generate_layout(scene, [0], 4096, 32, chunk_faces=leaf)
            seconds = time.perf_counter() - t
            print(f"{name:24s} {leaf:8d} {seconds:8.1f} {_covered(made, 4096):15,d}", flush=True)


def packing(assets: Path, names: list[str], size: int = 2048) -> None:
    """xatlas packing on the full grid against the half grid (``atlas.HALF_GRID_FACES``), at ``size``^2."""
    print(f"{'packing (2048^2)':28s} {'full s':>7s} {'half s':>7s} {'full texels':>12s} {'half texels':>12s}")
    for name in names:
        scene = load_scene(assets / name)
        members = [i for i, p in enumerate(scene.parts) if p.face_count]
        row = []
        for limit in (0, HALF_GRID_FACES):
            t = time.perf_counter()
            made = generate_layout(scene, members, size, max(2, round(size / 128)), half_grid_faces=limit)
            row.append((time.perf_counter() - t, _covered(made, size)))
        (t_full, c_full), (t_half, c_half) = row
        print(f"{name:28s} {t_full:7.2f} {t_half:7.2f} {c_full:12,d} {c_half:12,d} ({c_half / c_full:.3f})",
              flush=True)


def _covered(made, size: int) -> int:
    """Texels a bake of this layout samples (within half a texel diagonal of a triangle)."""
    tri = np.concatenate([layout.tri_uv for layout in made.layouts.values()]) * size
    hit = np.zeros(size * size, bool)
    hit[rasterize(tri, size, size, 1, CONSERVATIVE_REACH).sample] = True
    return int(hit.sum())


AUTO_WORKLOADS = ["stanford-bunny.obj", "fandisk.obj", "CesiumMilkTruck.glb", "teapot.obj", "alligator.obj",
                  "spot/spot_triangulated.obj", "Duck.glb", "ogre.obj", "igea.ply"]


def auto_choice(assets: Path) -> None:
    """Seconds of the sdf + ao stages through the grid and through the exact taps (best of 2 each)."""
    from aobake.estimators.stage import evaluate
    from aobake.backends import estimator_for
    from aobake.fields import grid

    print("auto's choice: sdf + ao seconds through the grid and the exact taps, and the tap cost that equals them")
    print(f"{'vertex bake':32s} {'nodes':>9s} {'taps':>9s} {'grid s':>7s} {'taps s':>7s} {'tap/node':>9s} {'auto':>5s}")
    ratios = []
    for name in AUTO_WORKLOADS:
        scene = load_scene(assets / name)
        samples = vertex_samples(scene)
        radius = resolve_radius(DEFAULTS, scene)
        seconds = {}
        for kind, cost in (("grid", float("inf")), ("taps", 0.0)):
            grid.TAP_COST = cost
            best = float("inf")
            for _ in range(2):
                t = time.perf_counter()
                occlusion = build_field(scene, samples, radius, DEFAULTS)
                evaluate(estimator_for(DEFAULTS), occlusion, samples, radius, DEFAULTS)
                best = min(best, time.perf_counter() - t)
            seconds[kind] = best
            counts = occlusion.field.counts()
        grid.TAP_COST = 1.0
        nodes = counts["grid_nodes_avoided"]
        taps = int(samples.active.sum()) * DEFAULTS.taps
        ratio = (seconds["taps"] / taps) / (seconds["grid"] / nodes)
        ratios.append(ratio)
        print(f"{name:32s} {nodes:9,d} {taps:9,d} {seconds['grid']:7.2f} {seconds['taps']:7.2f} {ratio:9.2f} "
              f"{'taps' if taps * grid.TAP_COST <= nodes else 'grid':>5s}", flush=True)
    print(f"tap/node cost: median {np.median(ratios):.2f}, range {min(ratios):.2f}-{max(ratios):.2f} "
          f"(grid.TAP_COST = {grid.TAP_COST})")


def bands(path: Path, size: int = 8192, runs: int = 5) -> None:
    """Seconds of the scattering texture kernels in one band of rows against ``jit.row_bands``."""
    import trimesh

    from aobake.core.jit import row_bands
    from aobake.sampling.raster import _count_pass, _sample_ranges
    from aobake.sampling.texels import _nearest_kernel

    mesh = trimesh.load(path, force="mesh", process=False)
    tri = mesh.visual.uv[mesh.faces] * [size, -size] + [0, size]  # glTF's v runs down the image
    hits = rasterize(tri, size, size, 1, CONSERVATIVE_REACH)
    end = int(hits.sample.max()) + 1
    keep, weight = np.empty(len(hits.sample), np.bool_), np.empty(len(hits.sample))
    check = size // 8  # the UV check's size (``uv.check_uv_set``: at most 1024^2)
    small = tri / 8
    k0, span = _sample_ranges(small, check, check, 1, 0.0)
    counts = np.zeros(check * check, np.int32)
    kernels = {
        "nearest hits": lambda cut: _nearest_kernel(hits.sample, hits.dist, end, size, 1, size, cut, keep, weight),
        "UV check counts": lambda cut: _count_pass(small, k0, span, check, cut, counts)}
    cuts = {"nearest hits": (np.array([0, end]), row_bands(-(-end // size), size, end)),
            "UV check counts": (np.array([0, check * check]), row_bands(check, check))}
    print(f"{path.name} at {size}^2, {len(hits.sample):,d} hits: one band against {len(cuts['nearest hits'][1]) - 1} bands")
    for name, kernel in kernels.items():
        seconds = {}
        for label, cut in zip(("one band", "banded"), cuts[name]):
            kernel(cut)  # compiled, warm
            times = []
            for _ in range(runs):
                t = time.perf_counter()
                kernel(cut)
                times.append(time.perf_counter() - t)
            seconds[label] = float(np.median(times))
        print(f"  {name:16s} one band {seconds['one band']:.3f} s, banded {seconds['banded']:.3f} s "
              f"({seconds['one band'] / seconds['banded']:.2f}x)", flush=True)


def closest_trees(assets: Path, runs: int = 3) -> None:
    import fcpw

    scene = load_scene(assets / "derived/stanford-bunny_subdiv2_1.1M.ply")
    captured, original = [], ExactSdf.unsigned_band

    def spy(self, points, limit, ordered=False):
        captured.append((np.array(points), limit))
        return original(self, points, limit, ordered)

    ExactSdf.unsigned_band = spy
    try:
        occlusion = build_field(scene, vertex_samples(scene), resolve_radius(DEFAULTS, scene), DEFAULTS)
    finally:
        ExactSdf.unsigned_band = original
    points = np.asfortranarray(np.concatenate([p for p, _ in captured]), np.float32)
    limit = max(limit for _, limit in captured)
    v, f = np.asarray(occlusion.exact.vertices, np.float32), np.asarray(occlusion.exact.faces, np.int32)
    print(f"fcpw trees of {len(f):,} triangles, {len(points):,} searches bounded by {limit:.3g}")
    for name in ("bvh_surface_area", "bvh_longest_axis_center"):
        builds, searches = [], []
        for _ in range(runs):
            tree = fcpw.scene_3D()
            tree.set_object_count(1)
            tree.set_object_vertices(v, 0)
            tree.set_object_triangles(f, 0)
            t = time.perf_counter()
            tree.build(getattr(fcpw.aggregate_type, name), True)
            builds.append(time.perf_counter() - t)
            hits = fcpw.interaction_3D_list()
            t = time.perf_counter()
            tree.find_closest_points(points, np.full(len(points), limit * limit, np.float32), hits)
            searches.append(time.perf_counter() - t)
        print(f"  {name:26s} build {np.median(builds):5.2f} s   searches {np.median(searches):5.2f} s", flush=True)


def fixed_costs(assets: Path, runs: int = 3) -> None:
    """Section 8: issue 40's changes against what they replaced."""
    import tempfile
    from operator import attrgetter

    import fcpw

    from aobake import bake
    from aobake.estimators import raytrace
    from aobake.geometry.closest import ClosestPoints
    from aobake.io.image import decode_native, encode_native
    from aobake.output import existing

    def stage(path, name, **changes):
        with tempfile.TemporaryDirectory() as tmp:
            return [bake(path, Path(tmp) / "o.gltf", texture=2048, **changes).timings[name] for _ in range(runs)]

    bottle = assets / "WaterBottle/PF_WaterBottle_MR.gltf"
    new = stage(bottle, "write")
    existing.own_texels, own = (lambda *args: False), existing.own_texels
    try:
        old = stage(bottle, "write")
    finally:
        existing.own_texels = own
    print(f"own texels / bilinear read, the bottle's write stage: {np.median(new):.3f} s against {np.median(old):.3f} s")
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(500_000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    keys, starts, near = rng.integers(0, 1 << 60, len(normals)), rng.normal(size=(len(normals), 3)).astype(np.float32), \
        np.float32(3.7e-7)

    def three_steps():
        dirs = raytrace.cosine_directions(normals, 16, None, np.float32, raytrace.point_uniforms(keys, 16, 5))
        origins = np.repeat(starts, 16, axis=0)
        origins += dirs.reshape(-1, 3) * near

    fused, steps = [], []
    for _ in range(runs + 1):  # (the first of each compiles or loads its kernels)
        t = time.perf_counter()
        raytrace.keyed_rays(keys, 5, normals, 16, starts, near)
        fused.append(time.perf_counter() - t)
        t = time.perf_counter()
        three_steps()
        steps.append(time.perf_counter() - t)
    print(f"keyed_rays / three steps (8M rays): {np.median(fused[1:]):.3f} s against {np.median(steps[1:]):.3f} s")
    scene = load_scene(bottle)
    radius = resolve_radius(DEFAULTS, scene)
    local = scene.vertices - scene.vertices.mean(axis=0)
    nodes = local[rng.integers(0, len(local), 300_000)] + rng.normal(0.0, radius / 4, (300_000, 3))
    limit = radius
    tree = ClosestPoints(local, scene.faces)
    hits = fcpw.interaction_3D_list()
    tree.scene.find_closest_points(np.asfortranarray(nodes, np.float32), np.full(len(nodes), limit * limit, np.float32),
                                   hits)
    t = time.perf_counter()
    np.fromiter(map(attrgetter("d"), hits), np.float64, len(nodes))
    mapped = time.perf_counter() - t
    t = time.perf_counter()
    np.fromiter((h.d for h in hits), np.float64, len(nodes))
    print(f"attrgetter / generator ({len(nodes):,} points near the bottle): {mapped:.3f} s against {time.perf_counter() - t:.3f} s")
    orm = decode_native((bottle.parent / "PF_WaterBottle_MR_occlusionRoughnessMetallic.png").read_bytes(), ".png")
    t = time.perf_counter()
    four = encode_native(orm, ".png")
    at4 = time.perf_counter() - t
    t = time.perf_counter()
    six = _level_six(orm)
    print(f"ORM PNG level 4 / 6: {at4:.3f} s, {len(four):,} bytes against {time.perf_counter() - t:.3f} s, "
          f"{len(six):,} bytes")


def _level_six(pixels) -> bytes:
    """The bottle's ORM as PNG at zlib level 6, Paeth, as ``io.image`` wrote it before (section 8)."""
    import tempfile

    import OpenImageIO as oiio

    with tempfile.NamedTemporaryFile(suffix=".png") as fh:
        spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], oiio.UINT8)
        spec.attribute("png:compressionLevel", 6)
        spec.attribute("png:filter", 128)
        out = oiio.ImageOutput.create(fh.name)
        out.open(fh.name, spec)
        out.write_image(pixels)
        out.close()
        return Path(fh.name).read_bytes()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--igea", action="store_true", help="also xatlas on igea.ply whole (about 3 minutes)")
    ap.add_argument("--auto", action="store_true", help="only auto's choice (section 5)")
    ap.add_argument("--bands", nargs="?", const="", metavar="GLB", help="only the banded kernels (section 6)")
    ap.add_argument("--closest", action="store_true", help="only fcpw's tree builds (section 7)")
    ap.add_argument("--fixed", action="store_true", help="only issue 40's changes (section 8)")
    args = ap.parse_args()
    if args.fixed:
        fixed_costs(args.assets)
        return
    if args.closest:
        closest_trees(args.assets)
        return
    if args.bands is not None:
        bands(Path(args.bands) if args.bands else args.assets / "CesiumMilkTruck.glb")
        return
    auto_choice(args.assets)
    if args.auto:
        return
    fields(args.assets)
    packing(args.assets, ["CesiumMilkTruck.glb", "Duck.glb", "spot/spot_triangulated.obj", "teapot.obj",
                          "fandisk.obj"])
    layouts(args.assets, ["stanford-bunny.obj"] + (["igea.ply"] if args.igea else []))


if __name__ == "__main__":
    main()
