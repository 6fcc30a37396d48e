"""Compile the kernels ahead: small bakes of the shipped samples that take every common path once, so that
numba's on-disk cache holds each kernel before the first real bake.

``pip install -e .`` runs this (the build backend, ``tools/packaging/backend.py``): numba compiles a kernel on its
first call, about 30 s for the set a texture bake uses, which every new environment would otherwise pay on
its first bake.  ``python -m aobake.tools.warm`` runs it by hand (after an install that skipped it, or in a
non-editable install, whose package folder numba caches into on its first use).

The bakes are built from shapes made here, not read from files, so a wheel needs no sample data: a box
on a floor under an arch (vertex and texture bakes, with every estimator and map) and a bumpy high-poly box
projected onto a plain one (high-to-low).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _scene(folder: Path) -> tuple[Path, Path, Path]:
    """(a small scene, a low-poly box, its high-poly twin) as OBJ files in ``folder``."""
    import trimesh

    floor = trimesh.creation.box(extents=(4, 0.2, 4))
    floor.apply_translation((0, -0.1, 0))
    block = trimesh.creation.box(extents=(1, 1, 1))
    block.apply_translation((0, 0.5, 0))
    arch = trimesh.creation.annulus(r_min=0.8, r_max=1.0, height=0.6, sections=24)
    arch.apply_translation((1.6, 0.0, 0))
    scene = trimesh.util.concatenate([floor, block.subdivide().subdivide(), arch])
    low = trimesh.creation.box(extents=(1, 1, 1)).subdivide().subdivide()
    high = trimesh.creation.icosphere(subdivisions=4)
    high.vertices = np.clip(high.vertices * 0.62, -0.5, 0.5) * (1 + 0.02 * np.sin(high.vertices * 20))
    paths = folder / "scene.obj", folder / "low.obj", folder / "high.obj"
    for mesh, path in zip((scene, low, high), paths):
        mesh.export(path)
    return paths


def warm(verbose: bool = True) -> float:
    """Run the warm-up bakes (nothing is kept); returns the seconds they took."""
    from aobake import bake

    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="aobake-warm-") as tmp:
        tmp = Path(tmp)
        scene, low, high = _scene(tmp)
        runs = [  # a texture bake first: it starts numba, so the vertex bakes after it take the kernels too
            (scene, "t.glb", dict(texture=128, maps=("ao", "bent-normal", "thickness"))),
            (scene, "t16.glb", dict(texture=128, bit_depth=16, supersample=2, method="cones")),
            (scene, "t.png", dict(texture=64, uv="generate")),
            ("t.glb", "tt.glb", dict(texture=128, method="grid")),  # on the first's UVs: an existing set, the grid
            ("t.glb", "te.glb", dict(texture=128, method="exact")),  # (auto takes the exact taps on so few)
            (scene, "v.glb", {}),
            (scene, "vg.glb", dict(method="grid")),
            (scene, "vc.glb", dict(method="cones", maps=("ao", "bent-normal", "thickness"))),
            (scene, "vr.glb", dict(method="raytrace", rays=16)),
            (scene, "ve.glb", dict(method="exact")),
            (scene, "vf.glb", dict(vertex_fit="least-squares")),
            (low, "h.glb", dict(texture=128, high=high)),
            (low, "hv.glb", dict(high=high)),
        ]
        for source, name, changes in runs:
            high_source = changes.pop("high", None)
            bake(tmp / source if isinstance(source, str) else source, tmp / name, high=high_source, **changes)
            if verbose:
                print(f"aobake: kernels warmed by {name} ({time.perf_counter() - started:.1f} s)", file=sys.stderr)
    return time.perf_counter() - started


if __name__ == "__main__":
    print(f"aobake: kernels compiled ahead in {warm():.1f} s", file=sys.stderr)
