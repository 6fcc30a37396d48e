"""High-to-low bakes at scale: the 1.1M-triangle bunny onto a 5,000-triangle decimation of it at 2048^2,
and igea onto a 10,000-triangle one at 4096^2.

    python benchmarks/high_to_low.py                 # bunny pair, 3 runs
    python benchmarks/high_to_low.py --igea --runs 1

The low-poly meshes are decimations made here with fast-simplification (``pip install
fast-simplification``; a benchmark need, not aobake's), written once under ``benchmarks/results/pairs``
(not committed: made again where missing).  Every figure is a fresh whole process (``python -m aobake bake
LOW OUT --high HIGH --texture SIZE --report``): wall seconds, peak resident memory, per-stage seconds and
the projection's counts, median of ``--runs``.
"""

from __future__ import annotations

import argparse
import json
import statistics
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
    {"key": "bunny1m-on-5k-2048", "high": "derived/stanford-bunny_subdiv2_1.1M.ply", "faces": 5000, "size": 2048,
     "target": "under 10 s and 2 GB"},
    {"key": "igea-on-10k-4096", "high": "igea.ply", "faces": 10000, "size": 4096, "optional": True, "target": "-"},
]


def decimated(high: Path, faces: int) -> Path:
    """A decimation of ``high`` to about ``faces`` triangles (PLY), made once."""
    out = PAIRS / f"{high.stem}_{faces}.ply"
    if out.exists():
        return out
    import fast_simplification
    import trimesh

    mesh = trimesh.load(high, process=False)
    v, f = fast_simplification.simplify(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32),
                                        target_reduction=1 - faces / len(mesh.faces))
    out.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(out)
    return out


def bake(low: Path, high: Path, size: int, runs: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out, report = Path(tmp) / "out.glb", Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "aobake", "bake", str(low), str(out), "--high", str(high), "--texture",
               str(size), "--report", str(report), "-q"]
        records = []
        for _ in range(runs):
            wall, _, _ = run_process(cmd)
            data = json.loads(report.read_text())
            records.append((wall, data))
    walls = [w for w, _ in records]
    stages = {k: statistics.median(d["timings"][k] for _, d in records) for k in records[0][1]["timings"]}
    counts = records[-1][1]["counts"]
    return {"walls": walls, "wall": statistics.median(walls), "peak_mib": max(d["peak_mib"] for _, d in records),
            "stages": stages, "counts": counts}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--igea", action="store_true")
    ap.add_argument("--assets", type=Path, default=ASSETS)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "high_to_low.json")
    args = ap.parse_args()
    results = []
    for w in WORKLOADS:
        if w.get("optional") and not args.igea:
            continue
        high = args.assets / w["high"]
        low = decimated(high, w["faces"])
        r = bake(low, high, w["size"], args.runs)
        c = r["counts"]
        print(f"{w['key']}: {r['wall']:.2f} s (runs {', '.join(f'{x:.2f}' for x in r['walls'])}), "
              f"{r['peak_mib']:.0f} MiB, target {w['target']}; {c['high_triangles']:,} high triangles, "
              f"{c['samples']:,} samples: {c['projected_hits']:,} hit, {c['projected_fallbacks']:,} fell back, "
              f"{c['projected_misses']:,} missed; stages " +
              " ".join(f"{k} {v:.2f}" for k, v in r["stages"].items()), flush=True)
        results.append(dict(w, **r))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
