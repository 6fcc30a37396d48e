"""High-to-low bakes at scale: a 1.6M-triangle scan (igea, loop-subdivided twice and decimated to 1.6M) and
the 1.1M-triangle bunny, each onto a 5,000-triangle decimation of it at 2048^2, and igea onto a
10,000-triangle one at 4096^2.

    python benchmarks/high_to_low.py                 # bunny pair, 3 runs
    python benchmarks/high_to_low.py --igea --runs 1
    python benchmarks/high_to_low.py --blender      # also Blender's selected-to-active Cycles AO bake
    python benchmarks/high_to_low.py --big --runs 1  # also a 17.8M-triangle source at 4096^2

The low-poly meshes are decimations made here with fast-simplification (``pip install
fast-simplification``; a benchmark need, not aobake's), written once under ``benchmarks/results/pairs``
(not committed: made again where missing).  Every figure is a fresh whole process (``python -m aobake bake
LOW OUT --high HIGH --texture SIZE --report``): wall seconds, peak resident memory, per-stage seconds and
the projection's counts, median of ``--runs``.  With ``--blender``, the peer in the same run: Blender's
selected-to-active Cycles AO bake (tests/blender/bake_selected_to_active.py: 64 samples, AO distance =
aobake's radius, cage extrusion = aobake's front ray distance, max ray distance = front + back) of the
same pair onto aobake's own layout (its output), one whole Blender process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.tools.study import run_process  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
PAIRS = ROOT / "benchmarks" / "results" / "pairs"
WORKLOADS = [
    # the workload: a scan of 1.5M triangles or more onto a 5k decimation at 2048^2.  The largest real
    # scan here is igea (269k); loop subdivision twice (4.3M) then decimation to 1.6M gives a scan-like,
    # irregular triangulation of its surface (made once under PAIRS)
    {"key": "igea1.6m-on-5k-2048", "high": "igea.ply", "loop": 2, "decimate": 1_600_000, "faces": 5000,
     "size": 2048, "target": "under 10 s, 6x Blender, 1.5 GB"},
    {"key": "bunny1m-on-5k-2048", "high": "derived/stanford-bunny_subdiv2_1.1M.ply", "faces": 5000, "size": 2048,
     "target": "under 10 s and 2 GB"},
    {"key": "igea-on-10k-4096", "high": "igea.ply", "faces": 10000, "size": 4096, "optional": True, "target": "-"},
    # a 17.8M-triangle source: the 1.1M bunny split twice more (midpoint), made once under PAIRS; onto the
    # same 5k decimation, at 4096^2 (--big)
    {"key": "bunny17m-on-5k-4096", "high": "derived/stanford-bunny_subdiv2_1.1M.ply", "split": 2, "faces": 5000,
     "size": 4096, "big": True, "target": "within this machine's memory"},
]


def split(high: Path, times: int) -> Path:
    """``high`` with every triangle split in four ``times`` times (trimesh's midpoint subdivision), made once."""
    out = PAIRS / f"{high.stem}_split{times}.ply"
    if out.exists():
        return out
    import trimesh

    from aobake.io.load import load_scene

    mesh = load_scene(high)
    v, f = mesh.vertices, mesh.faces
    for _ in range(times):
        v, f = trimesh.remesh.subdivide(v, f)
    out.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(out)
    return out


def refined(high: Path, loops: int, faces: int) -> Path:
    """``high`` loop-subdivided ``loops`` times (trimesh), then decimated to ``faces`` triangles, made once."""
    out = PAIRS / f"{high.stem}_loop{loops}_{faces // 1000}k.ply"
    if out.exists():
        return out
    import fast_simplification
    import trimesh

    from aobake.io.load import load_scene

    mesh = load_scene(high)
    v, f = trimesh.remesh.subdivide_loop(mesh.vertices, mesh.faces, iterations=loops)
    v, f = fast_simplification.simplify(np.asarray(v, np.float32), np.asarray(f, np.int32),
                                        target_reduction=1 - faces / len(f))
    out.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(out)
    return out


def decimated(high: Path, faces: int) -> Path:
    """A decimation of ``high`` to about ``faces`` triangles (PLY), made once."""
    out = PAIRS / f"{high.stem}_{faces}.ply"
    if out.exists():
        return out
    import fast_simplification
    import trimesh

    from aobake.io.load import load_scene

    mesh = load_scene(high)  # (aobake's loader: igea's PLY stores tristrips, which trimesh reads as points)
    v, f = fast_simplification.simplify(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32),
                                        target_reduction=1 - faces / len(mesh.faces))
    out.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(out)
    return out


def bake(low: Path, high: Path, size: int, runs: int, peer: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out, report = Path(tmp) / "out.glb", Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "aobake", "bake", str(low), str(out), "--high", str(high), "--texture",
               str(size), "--report", str(report), "-q"]
        records = []
        for _ in range(runs):
            wall, _, _ = run_process(cmd)
            data = json.loads(report.read_text())
            records.append((wall, data))
        blender_s = blender(out, high, size, records[-1][1]) if peer else None
    walls = [w for w, _ in records]
    stages = {k: statistics.median(d["timings"][k] for _, d in records) for k in records[0][1]["timings"]}
    counts = records[-1][1]["counts"]
    return {"walls": walls, "wall": statistics.median(walls), "peak_mib": max(d["peak_mib"] for _, d in records),
            "stages": stages, "counts": counts, "blender_s": blender_s}


def blender(baked: Path, high: Path, size: int, report: dict, samples: int = 64) -> float | None:
    """Whole-process seconds of Blender's selected-to-active AO bake onto ``baked``'s layout."""
    import shutil
    import time

    from aobake.io.gltf import open_document
    from aobake.io.load import load_scene
    from aobake.projection.stage import RAY_FRACTION

    exe = shutil.which("blender")
    if exe is None:
        return None
    doc = open_document(baked)
    k = next(m.occlusionTexture.texCoord or 0 for m in doc.gltf.materials if m.occlusionTexture is not None)
    front = back = RAY_FRACTION * load_scene(baked).diagonal
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run([exe, "-b", "--factory-startup", "--python-exit-code", "9", "--python",
                        str(ROOT / "tests" / "blender" / "bake_selected_to_active.py"), "--", str(baked), str(high),
                        "UVMap" if k == 0 else f"UVMap.{k:03d}", str(size), str(samples), str(report["radius"]),
                        str(front), str(front + back), str(Path(tmp) / "b.npy")], check=True, capture_output=True)
        return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--igea", action="store_true")
    ap.add_argument("--big", action="store_true", help="also the 17.8M-triangle source at 4096^2 (12 GB, minutes)")
    ap.add_argument("--blender", action="store_true", help="also time Blender's selected-to-active bake")
    ap.add_argument("--assets", type=Path, default=ASSETS)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "high_to_low.json")
    args = ap.parse_args()
    results = []
    for w in WORKLOADS:
        if (w.get("optional") and not args.igea) or (w.get("big") and not args.big):
            continue
        source = args.assets / w["high"]
        if w.get("loop"):
            source = refined(source, w["loop"], w["decimate"])
        low = decimated(source, w["faces"])
        high = split(source, w["split"]) if w.get("split") else source
        r = bake(low, high, w["size"], args.runs, args.blender)
        c = r["counts"]
        print(f"{w['key']}: {r['wall']:.2f} s (runs {', '.join(f'{x:.2f}' for x in r['walls'])}), "
              f"{r['peak_mib']:.0f} MiB, target {w['target']}; {c['high_triangles']:,} high triangles, "
              f"{c['samples']:,} samples: {c['projected_hits']:,} hit, {c['projected_fallbacks']:,} fell back, "
              f"{c['projected_misses']:,} missed; stages " +
              " ".join(f"{k} {v:.2f}" for k, v in r["stages"].items()) +
              (f"; Blender {r['blender_s']:.1f} s ({r['blender_s'] / r['wall']:.1f}x)" if r["blender_s"] else ""),
              flush=True)
        results.append(dict(w, **r))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
