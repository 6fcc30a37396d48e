"""Chart rims and seams: every estimator's map against a ray-traced bake of the same layout, and what the
hidden-sample rule costs (docs/accuracy.md, "Chart rims").

    python benchmarks/rims.py                 # every case, the cost on the truck at 2048^2 (3 runs each)
    python benchmarks/rims.py --quick         # the crate and the sunk box, 1 cost run
    python benchmarks/rims.py --json benchmarks/results/rims.json

Cases: the README's high-to-low crate (``samples/crate_low.glb`` from ``crate_high.glb``, 512^2, ``--floor
off``), the milk truck's own UVs (1024^2; parts sunk into one another), the teapot and a Kenney city
building (interpenetrating parts; a layout generated once, 512^2), and a box sunk into a slab (closed
form: beside a wall, cosine-weighted ray-traced AO within R is 1 - (acos c - c sqrt(1 - c^2)) / pi for
c = x / R).  Every map is baked on the one layout of its case; the reference is ``--method raytrace
--rays 256``.  Per estimator (``--hidden-rays 0``: the field's own answer at hidden samples, as before):

- mean |map - reference| by distance from the chart border (``aobake.tools.seams.rim_bands``): border
  (0-2 texels inside), near (2-4), interior, rim (outside, within 1.5: conservative texels and the
  padding's first ring);
- across UV seams read bilinearly from both sides (``seam_reads``): on smooth seams the mean and largest
  difference between the sides; on hard edges and where parts touch, each side's mean |difference| from
  the reference read at the same point.

The cost: whole-process seconds of the default bake of the truck at 2048^2 with the rule (``--hidden-rays
16``, the default) and without (``0``), median of ``--runs``, alternating in the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import aobake  # noqa: E402
from aobake.core.settings import bake_settings  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.pipeline import _compute  # noqa: E402
from aobake.projection.stage import load_sources  # noqa: E402
from aobake.report import Clock  # noqa: E402
from aobake.tools.seams import band_errors, seam_reads  # noqa: E402
from aobake.tools.study import machine, run_process  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
ESTIMATORS = {"default": {}, "default, --hidden-rays 0": {"hidden_rays": 0}, "grid": {"method": "grid"},
              "cones": {"method": "cones"}, "best": {"quality": "best"}}
REFERENCE = {"method": "raytrace", "rays": 256}


def sunk_box(folder: Path) -> Path:
    """A box sunk into a slab: the slab's top meets the box's sides in a concave crease, the box's sides
    below the top lie inside the slab (hidden)."""
    import trimesh

    slab = trimesh.creation.box(extents=(4.0, 0.4, 4.0))
    slab.apply_translation((0, -0.2, 0))
    box = trimesh.creation.box(extents=(1.0, 1.4, 1.0))
    box.apply_translation((0, 0.3, 0))  # from y = -0.4 (inside the slab) to 1.0
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(slab.vertices, slab.faces, 0.25)),
                       node_name="slab", geom_name="slab")
    scene.add_geometry(trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.25)),
                       node_name="box", geom_name="box")
    path = folder / "sunk_box.glb"
    scene.export(path)
    return path


def laid_out(path: Path, size: int, folder: Path) -> Path:
    """``path`` with the layout a texture bake generates for it (baked once; every map reads its UVs)."""
    out = folder / f"{path.stem}_layout.glb"
    aobake.bake(path, out, texture=size, uv="generate", hidden_rays=0)
    return out


def cases(folder: Path, quick: bool) -> list[dict]:
    out = [{"name": "crate (high-to-low, 512^2)", "file": ROOT / "samples" / "crate_low.glb",
            "high": ROOT / "samples" / "crate_high.glb", "size": 512, "extra": {"floor": "off"}},
           {"name": "box sunk into a slab (512^2)", "file": laid_out(sunk_box(folder), 512, folder), "size": 512,
            "extra": {"radius": 0.5}}]
    if not quick:
        out += [{"name": "milk truck (own UVs, 1024^2)", "file": ASSETS / "CesiumMilkTruck.glb", "size": 1024},
                {"name": "teapot (generated layout, 512^2)", "file": laid_out(ASSETS / "teapot.obj", 512, folder),
                 "size": 512},
                {"name": "kenney building-small-c (generated, 512^2)",
                 "file": laid_out(ASSETS / "kenney-city" / "building-small-c.glb", 512, folder), "size": 512}]
    return out


def measure(case: dict) -> dict:
    scene = load_scene(case["file"])
    high, cage = load_sources(scene, case.get("high"), None)

    def bake(changes):
        settings = bake_settings(None, {"texture": case["size"], "existing_occlusion": "replace",
                                        **case.get("extra", {}), **changes})
        start = time.perf_counter()
        computed = _compute(scene, settings, Clock(None), high, cage)
        return computed, time.perf_counter() - start

    reference, ref_s = bake(REFERENCE)
    seams = seam_reads(scene, reference.plan, reference.vertex_normals)
    ref_sides = seams.read(reference.images, reference.plan)
    rows = {}
    for name, changes in ESTIMATORS.items():
        computed, seconds = bake(changes)
        sides = seams.read(computed.images, computed.plan)
        smooth, hard = seams.smooth, ~seams.smooth
        gap = np.abs(sides[:, 0] - sides[:, 1])
        rows[name] = {"seconds": round(seconds, 2), **{k: round(v, 4) for k, v in
                      band_errors(computed.images, reference.images, computed.plan).items()},
                      "smooth seams mean": round(float(gap[smooth].mean()), 4) if smooth.any() else None,
                      "smooth seams max": round(float(gap[smooth].max()), 4) if smooth.any() else None,
                      "hard seams vs reference": round(float(np.abs(sides - ref_sides)[hard].mean()), 4)
                      if hard.any() else None,
                      "hidden": int(computed.result.hidden)}
    ref_gap = np.abs(ref_sides[:, 0] - ref_sides[:, 1])
    return {"case": case["name"], "reference seconds": round(ref_s, 2), "seam points": int(len(seams.image)),
            "smooth seam points": int(seams.smooth.sum()),
            "reference smooth seams mean": round(float(ref_gap[seams.smooth].mean()), 4) if seams.smooth.any()
            else None, "rows": rows}


def cost(runs: int, folder: Path) -> dict:
    truck = ASSETS / "CesiumMilkTruck.glb"
    times: dict[int, list[float]] = {16: [], 0: []}
    for _ in range(runs):
        for rays in times:
            cmd = [sys.executable, "-m", "aobake", "bake", str(truck), str(folder / "t.glb"), "--texture", "2048",
                   "--hidden-rays", str(rays), "-q"]
            times[rays].append(run_process(cmd)[0])
    with_rule, without = statistics.median(times[16]), statistics.median(times[0])
    return {"truck 2048^2 default, s (hidden rays 16)": round(with_rule, 2),
            "truck 2048^2, --hidden-rays 0, s": round(without, 2),
            "extra": f"{100 * (with_rule / without - 1):+.1f}%", "runs": runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        record = {"machine": machine(), "cases": []}
        for case in cases(folder, args.quick):
            result = measure(case)
            record["cases"].append(result)
            print(f"\n{result['case']}: {result['seam points']} seam points ({result['smooth seam points']} smooth); "
                  f"reference {result['reference seconds']} s, its smooth seams {result['reference smooth seams mean']}")
            keys = ["border", "near", "interior", "rim", "smooth seams mean", "smooth seams max",
                    "hard seams vs reference", "hidden", "seconds"]
            print(f"  {'':28s}" + "".join(f"{k[:14]:>15s}" for k in keys))
            for name, row in result["rows"].items():
                print(f"  {name:28s}" + "".join(f"{'-' if row[k] is None else row[k]:>15}" for k in keys))
        record["cost"] = cost(1 if args.quick else args.runs, folder)
        print("\ncost:", record["cost"])
    if args.json:
        args.json.write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
