"""High-to-low against Blender on real pairs (tests/pairs.py): the figures tests/test_blender_pairs.py holds the
ray tracer to, with the default's, ``--quality best``'s and both projection rules' beside them.

    python benchmarks/blender_pairs.py [--size 256] [--samples 512] [--json benchmarks/results/blender_pairs.json]

Per pair (a scan onto its decimation, a sculpt's overhangs, a prop's floaters): Blender's selected-to-active
Cycles AO bake (``--samples``, cage extrusion = the pair's ray distance, max ray distance twice it, the
low-poly hidden from rays) and aobake's bakes on the same layout, compared after a 9 x 9 box blur inside
the layout on the texels whose projection hit (``tests/pairs.agreement``): mean |difference| and the share
of texels off by more than 0.1, with each bake's seconds.  Needs Blender on PATH.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import pairs  # noqa: E402
from aobake.tools.seams import rim_bands  # noqa: E402

ROWS = {
    "raytrace, outside-in (default rule)": {"method": "raytrace"},
    "raytrace, --projection nearest": {"method": "raytrace", "projection": "nearest"},
    "default": {},
    "default, --projection nearest": {"projection": "nearest"},
    "--quality best": {"quality": "best"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=512)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    blender = shutil.which("blender")
    if blender is None:
        raise SystemExit("blender is not on PATH (apt-get install blender python3-numpy)")
    record = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, build in pairs.PAIRS.items():
            folder = Path(tmp) / name
            folder.mkdir()
            high, low, diagonal, distance = build(folder)
            radius = 0.1 * diagonal
            low_uv = pairs.laid_out(low, args.size)
            started = time.perf_counter()
            theirs = pairs.blender_bake(blender, low_uv, high, args.size, args.samples, radius, distance, distance)
            rows = {"Blender": {"seconds": round(time.perf_counter() - started, 1)}}
            for label, settings in ROWS.items():
                if settings.get("method") == "raytrace":
                    settings = {**settings, "rays": args.samples}
                started = time.perf_counter()
                baked, hit = pairs.our_bake(low_uv, high, args.size, radius, distance, folder, **settings)
                seconds = (time.perf_counter() - started) / 2  # (our_bake bakes twice: the file and the arrays)
                bands = rim_bands(baked.plan, 0)
                inside = (bands["border"] | bands["near"] | bands["interior"]) & hit
                rows[label] = {**pairs.agreement(baked.images[0].values, theirs, inside), "seconds": round(seconds, 1)}
            record[name] = rows
            print(f"\n{name} ({args.size}^2, {args.samples} samples, ray distance {distance:.3g}, radius {radius:.3g})")
            for label, row in rows.items():
                figures = (f"mean {row['mean']:.4f}, off by > 0.1: {100 * row['off']:.2f}% of {row['texels']:,} texels"
                           if "mean" in row else "")
                print(f"  {label:40s} {row['seconds']:6.1f} s  {figures}")
    if args.json:
        args.json.write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
