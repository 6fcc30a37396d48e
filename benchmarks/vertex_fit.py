"""Least-squares vertex baking against point samples: how well each shows the surface's AO, and its cost.

    python benchmarks/vertex_fit.py [--points 100000] [--rays 128] [--runs 3] [--assets ../shared/assets]

For each asset, the ground truth is ray-traced AO (``--rays`` cosine rays within the default radius) at
``--points`` random points spread by area over the surface (``aobake.tools.surface_error``); each bake's
vertex AO is judged by its barycentric interpolation at those points (mean absolute error), as a viewer
shows it.  The bakes (in process, ``compute_ao``): the default method with ``--vertex-fit point``,
``least-squares`` and ``auto`` (and which fit auto chose), and the same with ``--method raytrace --rays
64`` for point and least squares (the representation alone, without calcAO's model error).  Seconds are
whole ``aobake bake`` processes (``aobake.tools.study.run_process``, median of ``--runs``): point, least
squares, and a 64-ray Embree vertex bake (``--method raytrace --rays 64``, point samples).  Writes
``benchmarks/results/vertex_fit.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake import compute_ao  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.core.settings import DEFAULTS  # noqa: E402
from aobake.pipeline import resolve_radius  # noqa: E402
from aobake.tools.study import machine, run_process  # noqa: E402
from aobake.tools.surface_error import interpolation_error, surface_reference  # noqa: E402

ASSETS = [  # (file, kind)
    ("kenney-city/building-small-c.glb", "low-poly kit model"),
    ("deccer-cubes/SM_Deccer_Cubes_Textured_Complex.gltf", "low-poly cubes"),
    ("CesiumMilkTruck.glb", "game scene"),
    ("WaterBottle/PF_WaterBottle_MR.gltf", "game prop"),
    ("stanford-bunny.obj", "dense scan"),
    ("bunny.ply", "dense scan"),
]
TIMED = {"point": ["--vertex-fit", "point"], "least-squares": ["--vertex-fit", "least-squares"],
         "raytrace 64": ["--method", "raytrace", "--rays", "64", "--vertex-fit", "point"]}


def measure(path: Path, points: int, rays: int, runs: int) -> dict:
    """One asset's row: errors of each fit against the surface reference, auto's choice, and seconds."""
    scene = load_scene(path)
    radius = resolve_radius(DEFAULTS, scene)
    reference = surface_reference(scene, radius, points, rays)
    row = {"asset": path.name, "triangles": int(len(scene.faces)), "vertices": int(len(scene.vertices)),
           "errors": {}, "seconds": {}}
    for label, changes in (("point", {"vertex_fit": "point"}), ("least-squares", {"vertex_fit": "least-squares"}),
                           ("auto", {"vertex_fit": "auto"}),
                           ("raytrace 64 point", {"vertex_fit": "point", "method": "raytrace", "rays": 64}),
                           ("raytrace 64 least-squares", {"vertex_fit": "least-squares", "method": "raytrace",
                                                          "rays": 64})):
        baked = compute_ao(scene, **changes)
        row["errors"][label] = interpolation_error(scene, baked.vertex_ao, reference)
        if label == "auto":
            row["auto_chose"] = baked.report.counts["vertex_fit"]
    with tempfile.TemporaryDirectory() as tmp:
        for label, flags in TIMED.items():
            cmd = [sys.executable, "-m", "aobake", "bake", str(path), str(Path(tmp) / "out.glb"), "-q", *flags]
            row["seconds"][label] = statistics.median(run_process(cmd)[0] for _ in range(runs))
    return row


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    lines = ["| asset | triangles | vertices | error point | error least squares | error auto | auto chose "
             "| ray-traced 64: point / least squares | s point | s least squares | s raytrace 64 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        e, s = r["errors"], r["seconds"]
        lines.append(f"| {r['asset']} | {r['triangles']:,} | {r['vertices']:,} | {e['point']:.4f} | "
                     f"{e['least-squares']:.4f} ({e['point'] / e['least-squares']:.2f}x) | {e['auto']:.4f} | "
                     f"{r['auto_chose']} | {e['raytrace 64 point']:.4f} / {e['raytrace 64 least-squares']:.4f} "
                     f"({e['raytrace 64 point'] / e['raytrace 64 least-squares']:.2f}x) | {s['point']:.2f} | "
                     f"{s['least-squares']:.2f} | {s['raytrace 64']:.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--rays", type=int, default=128)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None, help="asset file names to run (default: all)")
    args = ap.parse_args()
    rows = []
    for name, kind in ASSETS:
        if args.only and Path(name).name not in args.only:
            continue
        row = measure(args.assets / name, args.points, args.rays, args.runs)
        row["kind"] = kind
        rows.append(row)
        print(f"{name}: {row}", file=sys.stderr, flush=True)
    out = ROOT / "benchmarks" / "results" / "vertex_fit.json"
    if not args.only:
        out.write_text(json.dumps({"machine": machine(), "points": args.points, "rays": args.rays,
                                   "runs": args.runs, "rows": rows}, indent=1))
    print(table(rows))


if __name__ == "__main__":
    main()
