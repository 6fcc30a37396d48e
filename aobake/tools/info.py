"""What the baker sees in a file: parts, counts, bounds, UV sets, topology, problems,
and which UV layout a texture bake (``--uv auto``) would use for each material, and why."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.io.load import load_scene
from aobake.core.settings import DEFAULTS
from aobake.sampling.uv import CHECK_RESOLUTION, plan_uvs


def describe(path: str | Path, variants: dict[str, str] | None = None) -> dict:
    """A summary of ``path`` as aobake loads it (raises LoadError like a bake would); ``variants``: a USD
    stage's variant selections."""
    import trimesh

    scene = load_scene(path, variants)
    lo, hi = scene.bounds
    v, f = scene.vertices, scene.faces
    area = np.linalg.norm(scene.face_cross(), axis=1) / 2
    merged = trimesh.Trimesh(v, f, process=True, validate=False)
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    missing_normals = int((~np.isfinite(scene.normals).all(axis=1) & used).sum())
    problems = list(scene.warnings)
    degenerate = int((area <= 1e-12 * scene.diagonal ** 2).sum())
    if degenerate:
        problems.append(f"{degenerate} zero-area triangles")
    if (~used).any():
        problems.append(f"{int((~used).sum())} vertices used by no triangle (AO 1)")
    if missing_normals:
        problems.append(f"{missing_normals} vertices without a normal in the file (computed from faces)")
    if not merged.is_watertight:
        problems.append("not watertight (open edges or non-manifold): the winding-number sign handles it")
    if not merged.is_winding_consistent:
        problems.append("inconsistent winding between neighbouring faces")
    fbx = None
    if scene.format == "fbx":  # the file's own unit and axes (Assimp applies both: io/fbx.py)
        from aobake.io.fbx_settings import read_settings

        settings = read_settings(scene.source)
        fbx = settings.describe()
        if settings.problem:
            problems.append(f"FBX GlobalSettings: {settings.problem}; FBX's defaults assumed")
    doc = scene.document
    nodes = len(doc.gltf.nodes) if doc else None
    plan = plan_uvs(scene, DEFAULTS.replace(texture=CHECK_RESOLUTION), generate=False)
    return {
        "file": str(scene.source),
        "format": scene.format,
        "fbx_settings": fbx,
        "usd": scene.usd.describe() if scene.usd is not None else None,
        "nodes": nodes,
        "compression": list(doc.compression) if doc else [],
        "parts": [{"name": p.name, "vertices": p.vertex_count, "triangles": p.face_count,
                   "uv_sets": p.texcoords, "double_sided": p.double_sided, "mirrored": p.flipped}
                  for p in scene.parts],
        "triangles": int(len(f)),
        "vertices": int(len(v)),
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "bbox_diagonal": scene.diagonal,
        "watertight": bool(merged.is_watertight),
        "winding_consistent": bool(merged.is_winding_consistent),
        "bodies": int(merged.body_count),
        "problems": problems,
        "texture_uv": [group.describe() for group in plan.groups],
        "texture_notes": list(plan.notes),
    }
