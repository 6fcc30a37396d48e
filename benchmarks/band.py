"""The band far from surfaces (fields/band.py): calcAO's per-vertex error against the exact SDF, and the SDF
searches, with every grid node searched and with the far odd nodes interpolated, the rule forced on every
mesh (the bake applies it to dense meshes alone: ``band.dense_mesh``).

    python benchmarks/band.py [--assets ../shared/assets] [--large]

``--large`` adds the 1.1M bunny (dense: there the forced rule is the one a bake applies).

Per-vertex bake, default settings (R = 10% of the diagonal, cell R/12); error in 8-bit steps (x 255), as
benchmarks/grid_error.py; ``searched``: the exact distance searches the grid took; seconds: the grid's build
and calcAO's evaluation, in process.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.fields import band  # noqa: E402
from aobake.fields import exact as exact_module  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.tools.accuracy import grid_errors  # noqa: E402

ASSETS = ["stanford-bunny.obj", "CesiumMilkTruck.glb", "spot/spot_triangulated.obj", "fandisk.obj", "ogre.obj",
          "igea.ply"]


def run(scene, interpolate: bool) -> dict:
    saved = band.MIN_NODES, band.DENSE_TRIANGLES
    searched = []
    original = exact_module.ExactSdf.unsigned_band, exact_module.ExactSdf.closest_band

    def count_band(self, points, limit, ordered=False):
        searched.append(len(points)) if ordered or len(points) <= 1 else None
        return original[0](self, points, limit, ordered)

    def count_closest(self, points, limit):
        searched.append(len(points))
        return original[1](self, points, limit)

    band.MIN_NODES, band.DENSE_TRIANGLES = (0, 0.0) if interpolate else (1 << 62, band.DENSE_TRIANGLES)
    exact_module.ExactSdf.unsigned_band, exact_module.ExactSdf.closest_band = count_band, count_closest
    try:
        row = grid_errors(scene, [1 / 12])[1]
    finally:
        band.MIN_NODES, band.DENSE_TRIANGLES = saved
        exact_module.ExactSdf.unsigned_band, exact_module.ExactSdf.closest_band = original
    return dict(row, searched=sum(searched))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--large", action="store_true", help="also the 1.1M bunny (minutes: its exact reference)")
    args = ap.parse_args()
    print(f"{'asset':28s} {'dense':>5s} | every node searched: {'mean':>5s} {'p99':>5s} {'searched':>9s} {'s':>5s} | "
          f"far nodes interpolated: {'mean':>5s} {'p99':>5s} {'searched':>9s} {'s':>5s}")
    for name in ASSETS + (["derived/stanford-bunny_subdiv2_1.1M.ply"] if args.large else []):
        scene = load_scene(args.assets / name)
        exact = exact_module.ExactSdf(scene.vertices, scene.faces)
        dense = band.dense_mesh(exact, 0.1 * scene.diagonal / 12)
        a, b = run(scene, False), run(scene, True)
        print(f"{name:28s} {'yes' if dense else 'no':>5s} | {'':21s} {a['mean'] * 255:5.2f} {a['p99'] * 255:5.2f} "
              f"{a['searched']:9,d} {a['seconds']:5.2f} | {'':23s} {b['mean'] * 255:5.2f} {b['p99'] * 255:5.2f} "
              f"{b['searched']:9,d} {b['seconds']:5.2f}", flush=True)


if __name__ == "__main__":
    main()
