"""The cone estimator against calcAO and ray tracing on the study set (a benchmark, not a test).

    python benchmarks/cones_study.py [--rays 1024] [--quick]

Runs ``aobake.tools.study.study`` (the engine of ``aobake bench``) on the study set's vertex bakes and the
truck's 1024^2 texture, with calcAO's default, the cones (``--quality best`` = 9 cones x 4 steps, and 16 x 6)
and the ray tracer at 16 and 64 rays, against a ray-traced reference of ``--rays`` stratified rays (its own
seed); every row's whole-process time is a fresh ``aobake bake``.  Prints one table and writes
``benchmarks/results/cones_study.json``.  The 1.1M-triangle bunny is left out (its 1024-ray reference
alone takes minutes); ``--quick``: the bunny and the truck only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.tools.study import Config, study  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
SET = [("stanford-bunny.obj", None), ("fandisk.obj", None), ("CesiumMilkTruck.glb", None),
       ("teapot.obj", None), ("alligator.obj", None), ("CesiumMilkTruck.glb", 1024)]
CONFIGS = [Config("calcAO default"), Config("cones 9x4 (best)", {"method": "cones"}),
           Config("cones 16x6", {"method": "cones", "cones": 16, "cone_steps": 6}),
           Config("raytrace 16", {"method": "raytrace", "rays": 16}),
           Config("raytrace 64", {"method": "raytrace", "rays": 64})]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1024)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    chosen = SET[:1] + SET[2:3] if args.quick else SET
    records = []
    print("| asset | setting | wall s | MAE | bias | corr |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, texture in chosen:
        r = study(ASSETS / name, texture, CONFIGS, reference_rays=args.rays)
        label = name + (f" {texture}^2" if texture else "")
        for row in r["rows"]:
            m = row["model"]
            print(f"| {label} | {row['label']} | {row['wall']:.2f} | {m['mae']:.3f} | {m['bias']:+.3f} | "
                  f"{m['corr']:.3f} |", flush=True)
        records.append({"asset": label, **r})
    print("\nmean over the assets:")
    for i, config in enumerate(CONFIGS):
        rows = [rec["rows"][i] for rec in records]
        mae = np.mean([row["model"]["mae"] for row in rows])
        wall = np.mean([row["wall"] for row in rows])
        print(f"  {config.label}: MAE {mae:.3f}, worst {max(row['model']['mae'] for row in rows):.3f}, "
              f"mean wall {wall:.2f} s")
    out = ROOT / "benchmarks" / "results" / "cones_study.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(records, indent=1, default=str))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
