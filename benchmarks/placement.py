"""Where an asset stands, and what a re-bake writes: the figures of issue 42 (tests/test_placement.py and
tests/test_rebake.py assert them; this prints them for any asset).

    python benchmarks/placement.py ../shared/assets/CesiumMilkTruck.glb
    python benchmarks/placement.py ../shared/assets/teapot.obj --texture 64 --uv generate
    python benchmarks/placement.py ../shared/assets/CesiumMilkTruck.glb --texture 512 --rebake

Placement: the whole input moved by 1e6, scaled by 1e-3 or 1e3 (and both), baked with each estimator
(calcAO, cones, best, raytrace at 16 rays); per placement, how many vertices (or texels) differ from
the bake where it stands, in 8-bit steps, and by how much at most.  Scaled by 1e-3 and moved by 1e6 an
asset is resolved to about 2e-8 of its size, float32's own resolution: no frame gives that back.

``--rebake``: the default bake of the file into a .glb, that output baked again with the same settings,
and whether the two files are the same bytes, with their AO images.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

import aobake
from aobake.io.load import load_scene

PLACEMENTS = [(1.0, 1e6), (1e-3, 0.0), (1e3, 0.0), (1e3, 1e6), (1e-3, 1e6)]
ESTIMATORS = {"calcAO": {}, "cones": {"method": "cones"}, "best": {"quality": "best"},
              "raytrace 16": {"method": "raytrace", "rays": 16}}


def steps(baked) -> np.ndarray:
    if baked.vertex_ao is not None:
        return np.round(baked.vertex_ao * 255)
    return np.concatenate([np.round(np.asarray(image.values, np.float64) * 255).ravel() for image in baked.images])


def placement(path: Path, settings: dict) -> None:
    scene = load_scene(path)
    for name, estimator in ESTIMATORS.items():
        here = aobake.compute_ao(scene, **settings, **estimator)
        line = [f"{name:12s} hidden {here.report.counts.get('hidden_samples_ray_traced', 0):6d}"]
        for scale, offset in PLACEMENTS:
            moved = dataclasses.replace(scene, vertices=scene.vertices * scale + offset)
            differ = np.abs(steps(here) - steps(aobake.compute_ao(moved, **settings, **estimator)))
            line.append(f"x{scale:g} +{offset:g}: {int((differ > 0).sum())} differ, max {int(differ.max())}")
        print(" | ".join(line))


def rebake(path: Path, settings: dict) -> None:
    with tempfile.TemporaryDirectory() as folder:
        first, second = Path(folder) / "first", Path(folder) / "second"
        first.mkdir()
        second.mkdir()
        aobake.bake(path, first / "o.glb", **settings)
        aobake.bake(first / "o.glb", second / "o.glb", **settings)
        a, b = (first / "o.glb").read_bytes(), (second / "o.glb").read_bytes()
        images = [len(aobake.compute_ao(p, **settings).images) for p in (first / "o.glb", second / "o.glb")]
        print(f"re-bake: {len(a):,} -> {len(b):,} bytes, {'the same bytes' if a == b else 'different bytes'}; "
              f"AO images {images[0]} -> {images[1]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", type=Path)
    parser.add_argument("--texture", type=int)
    parser.add_argument("--uv")
    parser.add_argument("--rebake", action="store_true", help="only the re-bake check")
    args = parser.parse_args()
    settings = {k: v for k, v in (("texture", args.texture), ("uv", args.uv)) if v is not None}
    if args.rebake:
        rebake(args.path, settings)
    else:
        placement(args.path, settings)


if __name__ == "__main__":
    main()
