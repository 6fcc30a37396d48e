"""The performance suite: aobake's workloads against the peers found installed, and how cost grows.

    python benchmarks/perf.py                      # workloads x 5 runs, peers, scaling; ~10 min
    python benchmarks/perf.py --runs 3 --igea      # also igea.ply at 4096^2 (xatlas: minutes)
    python benchmarks/perf.py --baseline /path/to/older/checkout   # "before" figures in the same run
    python benchmarks/perf.py --quick              # 1 run, no scaling (a smoke test of the suite)

Every figure is a whole process started fresh (``aobake bake ... --report``), median of ``--runs``:
wall seconds, the child's own peak resident memory (VmHWM), each stage's seconds, throughput (samples/s,
SDF values/s) and the SDF node count against the dense grid's.  Peers, on the same mesh, samples and
radius, in the same run:

- Embree (embreex) ray-traced AO: 64 cosine rays per sample, and, per vertex, the ray count whose Monte
  Carlo noise falls under 1/255 (measured here: the standard deviation of a vertex's estimate, from two seeds);
- Blender's Cycles AO bake (``blender`` on PATH, Debian's package) at 64 samples, on the very UV layout
  aobake baked (``benchmarks/blender_bake.py``), AO distance = aobake's radius.

Writes the JSON record (``--json``), its own block of docs/performance.md (the sections written by hand
around it are kept) and its log-log plot (``--doc``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.tools.study import machine, run_process# noqa: E402

WORKLOADS = [
    {"key": "bunny-vertex", "file": "stanford-bunny.obj", "args": [], "target": "under 1.5 s",
     "target_s": 1.5},
    {"key": "bunny1m-vertex", "file": "derived/stanford-bunny_subdiv2_1.1M.ply", "args": [],
     "target": "under 8 s, peak under 2 GB", "target_s": 8.0, "target_mib": 2048},
    {"key": "truck-2048", "file": "CesiumMilkTruck.glb", "args": ["--texture", "2048"], "target": "under 2 s",
     "target_s": 2.0},
    {"key": "igea-4096", "file": "igea.ply", "args": ["--texture", "4096"], "optional": True,
     "target": "under 60 s, peak under 4 GB", "target_s": 60.0, "target_mib": 4096},
]
NOISE_LIMIT = 1 / 255


def ours(path: Path, args: list[str], runs: int, tmp: Path, src: Path | None = None) -> dict:
    """Median whole-process figures of ``aobake bake path out.glb args`` (``src``: another checkout)."""
    out, report = tmp / "out.glb", tmp / "report.json"
    cmd = [sys.executable, "-m", entry_module(src or ROOT), "bake", str(path), str(out), *args, "--report", str(report),
           "-q"]
    records = []
    for _ in range(runs):
        if src is not None:
            wall, _, _ = _in(src, cmd)
        else:
            wall, _, _ = run_process(cmd)
        data = json.loads(report.read_text())
        records.append({"wall": wall, "peak_mib": data["peak_mib"], "stages": data["timings"],
                        "counts": data["counts"], "radius": data["radius"], "uv": data.get("uv", [])})
    walls = [r["wall"] for r in records]
    stages = {k: statistics.median(r["stages"][k] for r in records) for k in records[0]["stages"]}
    last = records[-1]
    c = last["counts"]
    result = {"runs": runs, "walls": walls, "wall": statistics.median(walls),
              "peak_mib": max(r["peak_mib"] for r in records), "stages": stages, "counts": c,
              "radius": last["radius"], "samples": c["samples"]}
    result["samples_per_s"] = c["samples"] / result["wall"]
    values = c.get("sdf_values_computed", c.get("grid_nodes_computed"))
    seconds = stages.get("sdf", 0) + (stages.get("ao", 0) if c.get("tap_field") else 0)  # taps: read in ao
    if values and seconds:
        result["sdf_values_per_s"] = values / seconds
    return result


def entry_module(src: Path) -> str:
    """The module that runs the command line in checkout ``src`` (``aobake.cli`` before the layout of
    issue 16)."""
    return "aobake" if (src / "aobake" / "__main__.py").exists() else "aobake.cli"


def _in(src: Path, cmd: list[str]):
    import os

    env = dict(os.environ, PYTHONPATH=str(src))
    start = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, cwd=src, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start, 0.0, ""


def peer(path: Path, size: int, rays: int, seed: int = 0) -> dict:
    """Embree AO on the samples aobake bakes (vertices, or the texels of its layout at ``size``)."""
    from aobake.io.image import encode_png
    from aobake.io.load import load_scene
    from aobake.pipeline import resolve_radius
    from aobake.estimators.raytrace import lift_directions, raytrace_ao
    from aobake.sampling.vertices import vertex_samples
    from aobake.core.settings import DEFAULTS
    from aobake.sampling.texels import ao_images, texel_samples
    from aobake.sampling.uv import plan_uvs

    settings = DEFAULTS.replace(texture=size or None)
    scene = load_scene(path)
    radius = resolve_radius(settings, scene)
    vertices = vertex_samples(scene)
    samples, texels, plan = vertices, None, None
    if size:
        plan = plan_uvs(scene, settings)
        texels = texel_samples(scene, plan, vertices.normals)
        samples = texels.samples
    ao = raytrace_ao(scene.vertices, scene.faces, samples.points, samples.normals, radius, rays,
                     active=samples.active, seed=seed, lift=lift_directions(samples)).ao
    if texels is not None:
        for image in ao_images(texels, ao, plan, settings.texture_padding):
            encode_png(image.values)
    return {"samples": int(samples.active.sum()), "rays": rays}


def embree(path: Path, size: int, rays: int) -> dict:
    """Whole-process wall and peak of ``peer`` in a fresh process."""
    cmd = [sys.executable, __file__, "--peer", str(path), str(size), str(rays)]
    wall, peak, out = run_process(cmd, capture=True)
    return {"wall": wall, "peak_mib": peak, **json.loads(out)}


def noise_free_rays(path: Path, limit: float = NOISE_LIMIT) -> dict:
    """The smallest square ray count whose Monte Carlo noise falls under ``limit``: the standard
    deviation of a vertex's estimate (stratified cosine rays), sqrt(mean (a - b)^2 / 2) over the vertices
    for two seeds a, b.  (Up to session 4 this was mean |a - b| / sqrt 2, which reads 0.8 of the standard
    deviation for Gaussian noise: it understated the noise; both are recorded.)"""
    from aobake.io.load import load_scene
    from aobake.pipeline import resolve_radius
    from aobake.estimators.raytrace import lift_directions, raytrace_ao
    from aobake.sampling.vertices import vertex_samples
    from aobake.core.settings import DEFAULTS

    scene = load_scene(path)
    s = vertex_samples(scene)
    radius = resolve_radius(DEFAULTS, scene)
    seen, mean_abs = {}, {}
    for rays in (64, 256, 1024, 4096):  # squares: the stratified counts (others are plain random)
        a = raytrace_ao(scene.vertices, scene.faces, s.points, s.normals, radius, rays, s.active, seed=1,
                        lift=lift_directions(s)).ao
        b = raytrace_ao(scene.vertices, scene.faces, s.points, s.normals, radius, rays, s.active, seed=2,
                        lift=lift_directions(s)).ao
        diff = (a - b)[s.active]
        seen[rays] = float(np.sqrt(np.mean(diff ** 2) / 2))
        mean_abs[rays] = float(np.abs(diff).mean() / np.sqrt(2))
        if seen[rays] < limit:
            break
    return {"rays": rays, "noise": seen, "mean_abs": mean_abs}


def blender(baked: Path, size: int, radius: float, samples: int = 64) -> dict | None:
    """Cycles AO bake of aobake's output (its UV layout) in a fresh Blender; None if Blender is missing."""
    exe = shutil.which("blender")
    if exe is None:
        return None
    from aobake.io.gltf import open_document

    doc = open_document(baked)
    sets = [m.occlusionTexture.texCoord or 0 for m in doc.gltf.materials if m.occlusionTexture is not None]
    k = max(set(sets), key=sets.count) if sets else 0
    uv_map = "UVMap" if k == 0 else f"UVMap.{k:03d}"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "b.json"
        start = time.perf_counter()
        subprocess.run([exe, "-b", "--factory-startup", "--python", str(ROOT / "benchmarks" / "blender_bake.py"),
                        "--", str(baked), uv_map, str(size), str(samples), str(radius), str(out)],
                       check=True, capture_output=True, timeout=1800)
        wall = time.perf_counter() - start
        data = json.loads(out.read_text())
    return {"wall": wall, "bake": data["bake"], "samples": samples, "uv_map": uv_map, "blender": data["blender"]}


def scaling(tmp: Path, assets: Path) -> dict:
    """Vertex bakes of a sphere over a floor from 1.3k to 1.3M triangles; the truck from 256^2 to 4096^2."""
    import trimesh

    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import box_mesh, write_gltf

    floor = box_mesh((-2, -1.6, -2), (2, -1, 2))
    rows = []
    for level in range(3, 9):
        sphere = trimesh.creation.icosphere(subdivisions=level)
        path = write_gltf(tmp / f"sphere{level}.glb", [dict(vertices=sphere.vertices, faces=sphere.faces),
                                                        dict(vertices=floor.vertices, faces=floor.faces)])
        r = ours(path, [], 1, tmp)
        rows.append({"triangles": len(sphere.faces) + len(floor.faces), **_brief(r)})
        print(f"  scaling: {rows[-1]['triangles']:>9,} triangles {r['wall']:7.2f} s {r['peak_mib']:7.0f} MiB",
              flush=True)
    textures = []
    for size in (256, 512, 1024, 2048, 4096):
        r = ours(assets / "CesiumMilkTruck.glb", ["--texture", str(size)], 1, tmp)
        textures.append({"size": size, **_brief(r)})
        print(f"  scaling: truck {size:>5}^2 {r['wall']:7.2f} s {r['peak_mib']:7.0f} MiB", flush=True)
    return {"vertex": rows, "texture": textures}


def _brief(r: dict) -> dict:
    return {k: r[k] for k in ("wall", "peak_mib", "samples", "stages")} | {
        "sdf_nodes": r["counts"].get("sdf_values_computed", r["counts"].get("grid_nodes_computed")),
        "dense_nodes": r["counts"].get("grid_nodes_dense")}


def plot(record: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    v = record["scaling"]["vertex"]
    x = [r["triangles"] for r in v]
    a.loglog(x, [r["wall"] for r in v], "o-", label="wall s")
    a.loglog(x, [r["stages"].get("sdf", 0) for r in v], "s--", label="sdf stage s")
    a.loglog(x, [r["peak_mib"] / 1000 for r in v], "^:", label="peak GB")
    a.loglog(x, [x[0] and v[0]["wall"] * t / x[0] for t in x], "k-", lw=0.5, label="linear")
    a.set_xlabel("triangles (sphere over a floor, vertex bake)")
    a.legend()
    a.grid(True, which="both", lw=0.3)
    t = record["scaling"]["texture"]
    s = [r["size"] ** 2 for r in t]
    b.loglog(s, [r["wall"] for r in t], "o-", label="wall s")
    b.loglog(s, [r["stages"].get("samples", 0) for r in t], "s--", label="texel sampling s")
    b.loglog(s, [r["stages"].get("sdf", 0) for r in t], "d--", label="sdf stage s")
    b.loglog(s, [r["peak_mib"] / 1000 for r in t], "^:", label="peak GB")
    b.loglog(s, [t[0]["wall"] * k / s[0] for k in s], "k-", lw=0.5, label="linear")
    b.set_xlabel("texels (CesiumMilkTruck, 256^2 to 4096^2)")
    b.legend()
    b.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


DOC_BEGIN = "<!-- benchmarks/perf.py --doc writes from here to its end mark; the sections after it are written by hand -->"
DOC_END = "<!-- end of benchmarks/perf.py --doc -->"


def write_doc(record: dict, path: Path) -> None:
    """The suite's own block of ``path`` (between ``DOC_BEGIN`` and ``DOC_END``) rewritten from ``record``;
    what the document holds around it (the sections written by hand) is kept as it is."""
    lines = [f"Regenerate: `{record['command']}` ({record['machine']}; {record['date']}). Whole processes, "
             f"median of {record['runs']} runs, default quality; the peers ran on the same mesh, samples and "
             f"radius in the same run. JSON: `{record['json']}`.", "",
             "## Targets (issue 6)", "",
             "| workload | target | before | now | peak MiB | met |", "| --- | --- | --- | --- | --- | --- |"]
    for w in record["workloads"]:
        r = w["ours"]
        before = w.get("before", {}).get("wall")
        ok = r["wall"] < w["target_s"] and r["peak_mib"] < w.get("target_mib", float("inf"))
        lines.append(f"| {w['file']} {' '.join(w['args']) or 'vertex bake'} | {w['target']} | "
                     f"{f'{before:.2f} s' if before else '-'} | {r['wall']:.2f} s | {r['peak_mib']:.0f} | "
                     f"{'yes' if ok else 'no'} |")
    lines += ["", "## Stages, throughput and SDF work", "",
              "| workload | samples | " + " | ".join(["load", "uv", "samples", "sdf", "ao", "write"]) +
              " | samples/s | SDF values/s | SDF values computed / dense grid nodes |", "|" + " --- |" * 11]
    for w in record["workloads"]:
        r = w["ours"]
        c = r["counts"]
        values = c.get("sdf_values_computed", c.get("grid_nodes_computed"))
        what = f" taps (a grid: {c['grid_nodes_avoided']:,} nodes)" if c.get("tap_field") else ""
        nodes = (f"{values:,}{what} / {c['grid_nodes_dense']:,} ({100 * values / max(c['grid_nodes_dense'], 1):.1f}%)"
                 if values else "-")
        stage = " | ".join(f"{r['stages'].get(k, 0):.2f}" for k in ["load", "uv", "samples", "sdf", "ao", "write"])
        lines.append(f"| {w['key']} | {r['samples']:,} | {stage} | {r['samples_per_s']:,.0f} | "
                     f"{r.get('sdf_values_per_s', 0):,.0f} | {nodes} |")
    lines += ["", "## Against the peers", "", "| workload | aobake s | peer | peer s | aobake is | issue aim |",
              "| --- | --- | --- | --- | --- | --- |"]
    for w in record["workloads"]:
        for p in w.get("peers", []):
            ratio = p["wall"] / w["ours"]["wall"]
            lines.append(f"| {w['key']} | {w['ours']['wall']:.2f} | {p['name']} | {p['wall']:.2f} | "
                         f"{ratio:.2f}x faster | {p.get('aim', '-')} |")
    if record.get("noise"):
        n = record["noise"]
        lines += ["", "Monte Carlo noise per vertex on the bunny, the standard deviation of a vertex's estimate "
                  "(sqrt(mean (a - b)^2 / 2) for two seeds a, b; in brackets the mean |a - b| / sqrt 2 that "
                  "sessions up to 4 used, 0.8 of it for Gaussian noise): "
                  + ", ".join(f"{k} rays {v * 255:.2f}/255 ({n.get('mean_abs', {}).get(k, float('nan')) * 255:.2f})"
                              for k, v in n["noise"].items())
                  + f"; under 1/255 from {n['rays']} rays."]
    if record.get("scaling"):
        lines += ["", "## Scaling", "", "![log-log: time and memory against triangles and texels]"
                  "(performance_scaling.png)", "", "| triangles | wall s | sdf s | peak MiB | SDF nodes |",
                  "| --- | --- | --- | --- | --- |"]
        for r in record["scaling"]["vertex"]:
            lines.append(f"| {r['triangles']:,} | {r['wall']:.2f} | {r['stages'].get('sdf', 0):.2f} | "
                         f"{r['peak_mib']:.0f} | {r['sdf_nodes'] or 0:,} |")
        lines += ["", "| texture | texel samples | wall s | samples s | sdf s | peak MiB |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for r in record["scaling"]["texture"]:
            lines.append(f"| {r['size']}^2 | {r['samples']:,} | {r['wall']:.2f} | "
                         f"{r['stages'].get('samples', 0):.2f} | {r['stages'].get('sdf', 0):.2f} | "
                         f"{r['peak_mib']:.0f} |")
    block = "\n".join([DOC_BEGIN, *lines, DOC_END])
    text = path.read_text() if path.exists() else f"# Performance\n\n{DOC_BEGIN}\n{DOC_END}\n"
    if DOC_BEGIN not in text or DOC_END not in text:
        raise SystemExit(f"{path}: no {DOC_BEGIN!r} ... {DOC_END!r} block to rewrite; the document is left as it is")
    before, after = text.split(DOC_BEGIN, 1)[0], text.split(DOC_END, 1)[1]
    path.write_text(before + block + after)


ASSETS = ROOT.parent / "shared" / "assets"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="1 run, no scaling")
    ap.add_argument("--igea", action="store_true", help="also igea.ply at 4096^2 (minutes)")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--no-scaling", action="store_true", help="skip the scaling runs (and the doc and plot)")
    ap.add_argument("--baseline", type=Path, default=None, help="an older checkout: its 'before' figures")
    ap.add_argument("--assets", type=Path, default=ASSETS)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "perf.json")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "performance.md")
    ap.add_argument("--peer", nargs=3, metavar=("FILE", "SIZE", "RAYS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peer:
        print(json.dumps(peer(Path(args.peer[0]), int(args.peer[1]), int(args.peer[2]))))
        return
    runs = 1 if args.quick else args.runs
    record = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "runs": runs, "workloads": [],
              "command": "python benchmarks/perf.py" + (" --igea" if args.igea else ""),
              "json": str(args.json.relative_to(ROOT)) if args.json.is_relative_to(ROOT) else str(args.json)}
    print(record["machine"], flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        noise = None
        for w in WORKLOADS:
            if w.get("optional") and not args.igea:
                continue
            path = args.assets / w["file"]
            entry = dict(w, ours=ours(path, w["args"], runs, tmp))
            r = entry["ours"]
            print(f"{w['key']:16s} {r['wall']:7.2f} s (runs {', '.join(f'{x:.2f}' for x in r['walls'])}) "
                  f"{r['peak_mib']:6.0f} MiB  stages " +
                  " ".join(f"{k} {v:.2f}" for k, v in r["stages"].items()), flush=True)
            if args.baseline:
                entry["before"] = ours(path, w["args"], 1 if w.get("optional") else min(runs, 3), tmp,
                                       src=args.baseline.resolve())
                print(f"{'':16s} before: {entry['before']['wall']:.2f} s", flush=True)
            if not args.no_peers:
                size = int(w["args"][1]) if w["args"] else 0
                peers = [dict(embree(path, size, 64), name="Embree, 64 rays",
                              aim="at least 5x" if size else "no slower")]
                if not size:
                    noise = noise or noise_free_rays(args.assets / "stanford-bunny.obj")
                    peers.append(dict(embree(path, 0, noise["rays"]), name=f"Embree, {noise['rays']} rays "
                                                                            f"(noise < 1/255)", aim="at least 10x"))
                if size and w["key"].startswith("truck"):
                    bake_args = w["args"]
                    subprocess.run([sys.executable, "-m", "aobake", "bake", str(path), str(tmp / "for_blender.glb"),
                                    *bake_args, "-q"], check=True)
                    b = blender(tmp / "for_blender.glb", size, r["radius"])
                    if b:
                        peers.append(dict(b, name=f"Blender {b['blender']} Cycles AO, 64 samples",
                                          aim="at least 15x"))
                entry["peers"] = peers
                for p in peers:
                    print(f"{'':16s} {p['name']}: {p['wall']:.2f} s ({p['wall'] / r['wall']:.2f}x)", flush=True)
            record["workloads"].append(entry)
        record["noise"] = noise
        if not (args.quick or args.no_scaling):
            record["scaling"] = scaling(tmp, args.assets)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(record, indent=1))
    if not (args.quick or args.no_scaling):
        write_doc(record, args.doc)
        plot(record, args.doc.with_name("performance_scaling.png"))
    print(f"wrote {args.json}" + ("" if args.quick or args.no_scaling else f", {args.doc}"))


if __name__ == "__main__":
    main()
