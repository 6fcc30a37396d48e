"""The cone estimator against calcAO and ray tracing on the study set (a benchmark, not a test).

    python benchmarks/cones_study.py [--rays 1024] [--quick]
    python benchmarks/cones_study.py --plot-only     # docs/cones_curve.png from the last run's record

Runs ``aobake.tools.study.study`` (the engine of ``aobake bench``) on the study set's vertex bakes and the
truck's 1024^2 texture, with calcAO's default, the cones (9 cones x 4 steps alone, and fitted to 256-ray tracing on 2,048
samples: ``--quality best``; 16 x 6)
and the ray tracer at 16 and 64 rays, against a ray-traced reference of ``--rays`` stratified rays (its own
seed); every row's whole-process time is a fresh ``aobake bake``.  Prints one table and writes
``benchmarks/results/cones_study.json`` and ``docs/cones_curve.png``: mean error against mean whole-process
time, one line per family (calcAO, cones, ray tracing), the Pareto front marked, and each workload's points
faint behind.  The 1.1M-triangle bunny is left out (its 1024-ray reference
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
CONFIGS = [Config("calcAO default"), Config("cones 9x4", {"method": "cones"}),
           Config("cones 9x4 + fit (best)", {"method": "cones", "fit_rays": 256}),
           Config("cones 16x6", {"method": "cones", "cones": 16, "cone_steps": 6}),
           Config("raytrace 16", {"method": "raytrace", "rays": 16}),
           Config("raytrace 64", {"method": "raytrace", "rays": 64})]


RECORD = ROOT / "benchmarks" / "results" / "cones_study.json"
CURVE = ROOT / "docs" / "cones_curve.png"
FAMILIES = {"calcAO": ("calcAO",), "cones": ("cones",), "ray tracing": ("raytrace",)}


def plot(records: list[dict], path: Path = CURVE) -> None:
    """Mean MAE against mean wall time per setting, a line per family, the Pareto front marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [row["label"] for row in records[0]["rows"]]
    mean = {label: (np.mean([rec["rows"][i]["wall"] for rec in records]),
                    np.mean([rec["rows"][i]["model"]["mae"] for rec in records])) for i, label in enumerate(labels)}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for rec in records:  # every workload, faint (but the alligator's: nothing occludes it, every error is 0)
        if max(r["model"]["mae"] for r in rec["rows"]) > 1e-4:
            ax.plot([r["wall"] for r in rec["rows"]], [r["model"]["mae"] for r in rec["rows"]], ".", color="0.8")
    for family, prefixes in FAMILIES.items():
        members = sorted((mean[label] + (label,) for label in labels if label.startswith(prefixes)))
        ax.plot([m[0] for m in members], [m[1] for m in members], "o-", label=family)
        for wall, mae, label in members:
            ax.annotate(label, (wall, mae), fontsize=7, xytext=(4, 4), textcoords="offset points")
    points = sorted(mean.values())
    front, best = [], float("inf")
    for wall, mae in points:  # cheapest first: a point is on the front if nothing cheaper is as good
        if mae < best:
            front.append((wall, mae))
            best = mae
    ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=1, label="Pareto front (mean)")
    ax.set(xlabel="mean whole-process wall time (s)", ylabel="mean |AO - ray-traced AO| (1024 rays)",
           title="Error against time (the rays' noise is not in it: cones have none)", xscale="log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1024)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plot-only", action="store_true", help="only the plot, from the last run's record")
    args = ap.parse_args()
    if args.plot_only:
        plot(json.loads(RECORD.read_text()))
        return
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
    RECORD.parent.mkdir(parents=True, exist_ok=True)
    RECORD.write_text(json.dumps(records, indent=1, default=str))
    print(f"wrote {RECORD}")
    plot(records)


if __name__ == "__main__":
    main()
