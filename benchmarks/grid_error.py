"""Grid cell size against error and time (the cell-size table of docs/how-it-works.md).

    python benchmarks/grid_error.py [--assets ../shared/assets]

Per-vertex bake, default settings (R = 10% of the diagonal); error of the grid
against the exact SDF, in 8-bit steps (x 255).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from aobake.tools.accuracy import grid_errors
from aobake.io.load import load_scene

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ["stanford-bunny.obj", "CesiumMilkTruck.glb", "spot/spot_triangulated.obj", "fandisk.obj", "ogre.obj"]
RATIOS = [1 / 8, 1 / 12, 1 / 16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    args = ap.parse_args()
    print(f"{'asset':30s} {'cell':>5s} {'seconds':>8s} {'mean/255':>9s} {'p99/255':>8s} {'max/255':>8s}")
    for name in ASSETS:
        for row in grid_errors(load_scene(args.assets / name), RATIOS):
            cell = "exact" if row["ratio"] is None else f"R/{1 / row['ratio']:.0f}"
            print(f"{name:30s} {cell:>5s} {row['seconds']:8.2f} {row['mean'] * 255:9.2f} "
                  f"{row['p99'] * 255:8.2f} {row['max'] * 255:8.1f}", flush=True)


if __name__ == "__main__":
    main()
