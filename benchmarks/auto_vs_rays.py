"""Every vertex bake of the shared assets: the default ``--method auto`` against ray tracing at 64 rays.

    python benchmarks/auto_vs_rays.py [--assets ../shared/assets] [--runs 5]

Issue 18 asks that ``auto``'s choice (the grid, or the exact taps where they are no more than the grid's
nodes) hold every vertex bake no slower than Embree with 64 rays.  Both sides are a fresh ``aobake bake
FILE out.glb`` (the same loader, samples and writer; the rays through ``--method raytrace --rays 64``,
which is Embree), median of ``--runs`` whole-process wall times, the two run in turn, in ABBA order (so
neither always runs first).  Beside the walls, the median of the stages that differ (sdf + ao, from each
run's report): a small bake's process is mostly interpreter start, imports and load, whose noise (+-0.15 s
here) hides differences of a few hundredths.  Prints one table (also as Markdown) and writes
``benchmarks/results/auto_vs_rays.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile

import numpy as np
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from perf import ours  # noqa: E402
from aobake.tools.study import machine  # noqa: E402

MESHES = (".gltf", ".glb", ".obj", ".ply", ".stl", ".off")
RECORD = ROOT / "benchmarks" / "results" / "auto_vs_rays.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    files = sorted(p for p in args.assets.rglob("*") if p.suffix.lower() in MESHES)
    rows = []
    print(f"{'vertex bake':42s} {'vertices':>9s} {'auto':>5s} {'auto s':>7s} {'64 rays s':>9s} {'rays/auto':>9s} "
          f"{'sdf+ao auto':>11s} {'rays':>6s}", flush=True)
    rays_args = ["--method", "raytrace", "--rays", "64"]
    with tempfile.TemporaryDirectory() as tmp:
        for path in files:
            name = path.relative_to(args.assets).as_posix()
            try:  # (alternating, so the machine's drift falls on both alike)
                runs = []
                for i in range(args.runs):
                    if i % 2:
                        rays = ours(path, rays_args, 1, Path(tmp))
                        runs.append((ours(path, [], 1, Path(tmp)), rays))
                    else:
                        runs.append((ours(path, [], 1, Path(tmp)), ours(path, rays_args, 1, Path(tmp))))
            except RuntimeError as error:  # (a file the bake refuses: its reason, and on to the next)
                print(f"{name:42s} refused: {str(error).strip().splitlines()[-1]}", flush=True)
                continue
            auto = dict(runs[0][0], walls=[a["wall"] for a, _ in runs])
            rays = {"walls": [r["wall"] for _, r in runs]}
            auto["wall"], rays["wall"] = float(np.median(auto["walls"])), float(np.median(rays["walls"]))
            choice = "taps" if auto["counts"].get("tap_field") else "grid"
            work = [[r["stages"].get("sdf", 0.0) + r["stages"].get("ao", 0.0) for r in pair] for pair in runs]
            row = {"file": name, "vertices": auto["samples"], "choice": choice, "auto_s": auto["wall"],
                   "rays64_s": rays["wall"], "ratio": rays["wall"] / auto["wall"],
                   "auto_work_s": float(np.median([a for a, _ in work])),
                   "rays64_work_s": float(np.median([r for _, r in work])),
                   "auto_walls": auto["walls"], "rays64_walls": rays["walls"]}
            rows.append(row)
            print(f"{name:42s} {row['vertices']:9,d} {choice:>5s} {row['auto_s']:7.2f} {row['rays64_s']:9.2f} "
                  f"{row['ratio']:9.2f} {row['auto_work_s']:11.3f} {row['rays64_work_s']:6.3f}", flush=True)
    slower = [r["file"] for r in rows if r["ratio"] < 1]
    print(f"\n{len(rows)} vertex bakes; auto slower than 64 rays on {len(slower)}: {', '.join(slower) or 'none'}")
    slower = [r["file"] for r in rows if r["auto_work_s"] > r["rays64_work_s"]]
    print(f"auto's sdf + ao slower than the rays' on {len(slower)}: {', '.join(slower) or 'none'}")
    print("\n| vertex bake | vertices | auto's choice | auto s | 64 rays s | 64 rays / auto | sdf + ao: auto s | 64 rays s |"
          "\n| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['file']} | {r['vertices']:,d} | {r['choice']} | {r['auto_s']:.2f} | {r['rays64_s']:.2f} | "
              f"{r['ratio']:.2f} | {r['auto_work_s']:.3f} | {r['rays64_work_s']:.3f} |")
    RECORD.write_text(json.dumps({"machine": machine(), "runs": args.runs, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
