"""What lifting vertex rays off hard edges changed in the ray-traced reference (a benchmark, not a test).

    python benchmarks/hard_edges.py [--assets ../shared/assets] [--rays 1024] [FILE ...]

Each vertex bake's reference (``raytrace_ao``, 1024 stratified rays, seed 1, the study's) with the rays
lifted along each vertex's own normal, as before commit 5586c10, and along the mean normal of its position
(``estimators.raytrace.lift_directions``): mean AO of both, the mean change, and the share of vertices that
moved by more than 0.1.  Meshes without split vertices print no change.  Both columns count hits from
``geometry.rays.NEAR`` on (since commit 9ec2eb0): lifted along its own normal a vertex of a concave edge now
reads light rather than black (its rays into the other face start in it and pass through).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.core.settings import DEFAULTS  # noqa: E402
from aobake.estimators.raytrace import lift_directions, raytrace_ao  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.pipeline import resolve_radius  # noqa: E402
from aobake.sampling.vertices import vertex_samples  # noqa: E402

DEFAULT_FILES = ("CesiumMilkTruck.glb", "kenney-city/building-small-c.glb",
                 "deccer-cubes/SM_Deccer_Cubes_Textured_Complex.gltf", "stanford-bunny.obj")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", default=DEFAULT_FILES)
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--rays", type=int, default=1024)
    args = ap.parse_args()
    print(f"{'vertex bake':52s} {'own normal':>10s} {'mean normal':>11s} {'|change|':>8s} {'> 0.1':>6s}")
    for name in args.files:
        scene = load_scene(args.assets / name)
        samples = vertex_samples(scene)
        radius = resolve_radius(DEFAULTS, scene)
        faces = scene.occluder_faces(False)
        old, new = (raytrace_ao(scene.vertices, faces, samples.points, samples.normals, radius, args.rays,
                                samples.active, seed=1, lift=lift).ao for lift in (None, lift_directions(samples)))
        change = np.abs(new - old)[samples.active]
        print(f"{name:52s} {old.mean():10.3f} {new.mean():11.3f} {change.mean():8.4f} {np.mean(change > 0.1):6.3f}",
              flush=True)


if __name__ == "__main__":
    main()
