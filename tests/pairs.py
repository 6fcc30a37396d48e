"""High-to-low pairs made from the shared assets, for the peer comparisons with Blender (tests/test_blender_pairs.py,
benchmarks/blender_pairs.py).

- ``scan``: stanford-bunny.obj (a 69k-triangle scan with holes and folds) as the high-poly source, onto its
  decimation to about 1,600 triangles (fast-simplification's quadric decimation) as the low-poly mesh;
- ``overhang``: a sculpt-like sphere whose meridian ridges lean over to one side (overhangs: along the normal
  from outside, the ridge is met before the groove it hangs over), onto a 1,280-triangle icosphere around it;
- ``floaters``: a box with discs floating a hair above its faces (the high-poly "floaters" of a hard-surface
  prop), onto a tessellated box just outside it.

Each builder writes HIGH (a .glb: Blender's glTF importer turns it to Z-up as it does the laid-out LOW, where
its PLY importer would not) and LOW files into a folder and returns their paths and the pair's scale (the
low-poly bounding box's diagonal, the bake's radius is 10% of it) and the ray distance (front and back) the
pair needs, as an artist sets a cage: 1.5% of the diagonal, or past the overhang's crests.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from conftest import ASSETS


def scan(folder: Path) -> tuple[Path, Path, float, float]:
    import fast_simplification

    source = trimesh.load(ASSETS / "stanford-bunny.obj", process=False, force="mesh")
    high = folder / "scan_high.glb"
    source.export(high)
    lv, lf = fast_simplification.simplify(np.asarray(source.vertices, np.float32), np.asarray(source.faces),
                                          target_reduction=0.977)
    low_mesh = trimesh.Trimesh(lv, lf, process=False)
    low = folder / "scan_low.ply"
    low_mesh.export(low)
    diagonal = float(np.linalg.norm(low_mesh.extents))
    return high, low, diagonal, 0.015 * diagonal


def overhang(folder: Path) -> tuple[Path, Path, float, float]:
    sphere = trimesh.creation.icosphere(subdivisions=6)
    p = sphere.vertices
    lon = np.arctan2(p[:, 2], p[:, 0])
    lat = np.arcsin(np.clip(p[:, 1], -1, 1))
    ridge = np.maximum(0.0, np.sin(8 * lon)) ** 2 * np.cos(lat) ** 2  # 8 ridges, none at the poles
    east = np.column_stack([-np.sin(lon), np.zeros_like(lon), np.cos(lon)])  # the tangent along longitude
    v = p * (1 + 0.18 * ridge)[:, None] + (0.16 * ridge ** 1.5)[:, None] * east  # the crest leans east
    high = folder / "overhang_high.glb"
    trimesh.Trimesh(v, sphere.faces, process=False).export(high)
    low_mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.09)
    low = folder / "overhang_low.ply"
    low_mesh.export(low)
    return high, low, float(np.linalg.norm(low_mesh.extents)), 0.12  # the cage reaches past the crests


def floaters(folder: Path) -> tuple[Path, Path, float, float]:
    v, f = trimesh.remesh.subdivide_to_size(*_box(1.0), 0.2)
    # flat faces with hard edges (vertices split at them), as a hard-surface prop's, not normals averaged round
    body = trimesh.Trimesh(v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3), process=False)
    parts = [body]
    for axis in range(3):
        for side in (-1.0, 1.0):
            for a, b in ((-0.25, -0.25), (0.25, 0.25), (-0.25, 0.25)):
                disc = trimesh.creation.cylinder(radius=0.09, height=0.02, sections=24)
                disc.apply_transform(trimesh.geometry.align_vectors((0, 0, 1), np.eye(3)[axis] * side))
                centre = np.zeros(3)
                centre[axis] = side * (0.5 + 0.004 + 0.01)  # 0.004 above the face, 0.02 thick
                rest = [k for k in range(3) if k != axis]
                centre[rest[0]], centre[rest[1]] = a, b
                disc.apply_translation(centre)
                parts.append(disc)
    high = folder / "floaters_high.glb"
    whole = trimesh.util.concatenate(parts)
    trimesh.Trimesh(whole.vertices, whole.faces, vertex_normals=whole.vertex_normals, process=False).export(high)
    low_mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(*_box(1.02), 0.25))
    low = folder / "floaters_low.ply"
    low_mesh.export(low)
    diagonal = float(np.linalg.norm(low_mesh.extents))
    return high, low, diagonal, 0.015 * diagonal


def _box(size: float):
    box = trimesh.creation.box(extents=(size, size, size))
    return box.vertices, box.faces


PAIRS = {"scan": scan, "overhang": overhang, "floaters": floaters}


def laid_out(low: Path, size: int) -> Path:
    """``low`` with the layout an aobake texture bake generates (both bakers then bake on its TEXCOORD_0)."""
    import aobake

    out = low.with_name(low.stem + "_uv.glb")
    aobake.bake(low, out, texture=size, uv="generate", existing_occlusion="replace")
    return out


def blender_bake(blender: str, low_uv: Path, high: Path, size: int, samples: int, radius: float, front: float,
                 back: float) -> np.ndarray:
    """Blender's selected-to-active Cycles AO bake of ``high`` onto ``low_uv``'s layout (tests/blender/
    bake_selected_to_active.py): cage extrusion ``front``, max ray distance ``front + back``, the low-poly
    mesh hidden from rays; (size, size) float32, row 0 at the top."""
    import subprocess

    out = low_uv.with_name(low_uv.stem + f"_blender_{samples}.npy")
    script = Path(__file__).resolve().parent / "blender" / "bake_selected_to_active.py"
    run = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "9", "--python", str(script), "--",
                          str(low_uv), str(high), "UVMap", str(size), str(samples), str(radius), str(front),
                          str(front + back), str(out)], capture_output=True, text=True, timeout=900)
    if run.returncode or not out.is_file():
        raise RuntimeError(run.stdout[-3000:] + run.stderr[-3000:])
    return np.load(out)


BLUR = 9  # texels: the box blur that averages a Monte Carlo bake's noise out before two bakes are compared


def agreement(ours: np.ndarray, theirs: np.ndarray, inside: np.ndarray) -> dict:
    """Mean |difference| and the share of texels off by more than 0.1, after a BLUR x BLUR box blur of both
    maps inside the layout (``inside``: texel centres inside a triangle whose projection hit, less the ring at each chart's
    border where each rasteriser's own edge rule decides whether a texel is baked (Blender's margin-0 bake
    leaves some at 0); the blur is normalised there, so no texel outside it leaks in)."""
    from scipy.ndimage import binary_erosion, uniform_filter

    inside = binary_erosion(inside, iterations=2)

    weight = uniform_filter(inside.astype(np.float64), BLUR, mode="constant")

    def blurred(image):
        return uniform_filter(np.where(inside, image, 0.0), BLUR, mode="constant") / np.maximum(weight, 1e-12)

    diff = np.abs(blurred(ours) - blurred(theirs))[inside]
    return {"mean": float(diff.mean()), "off": float((diff > 0.1).mean()), "texels": int(inside.sum())}


def our_bake(low_uv: Path, high: Path, size: int, radius: float, distance: float, folder: Path, **settings):
    """aobake's high-to-low bake of the pair on ``low_uv``'s own layout (``--uv existing``, the same ray
    distances as Blender's cage): (the AO map, the texels whose projection hit the high-poly surface, from
    the ``--miss-map``: fallbacks and misses are each baker's own business)."""
    import aobake
    from aobake.output.missmap import COLORS

    from conftest import read_image

    out, misses = folder / "ours.glb", folder / "ours_misses.png"
    aobake.bake(low_uv, out, high=high, miss_map=misses, texture=size, uv="existing", radius=radius,
                ray_front=distance, ray_back=distance, existing_occlusion="replace", **settings)
    baked = aobake.compute_ao(low_uv, high=high, texture=size, uv="existing", radius=radius, ray_front=distance,
                              ray_back=distance, existing_occlusion="replace", **settings)
    colours = read_image(misses)
    hit = np.abs(colours - COLORS[1]).max(axis=2) < 0.02
    return baked, hit
