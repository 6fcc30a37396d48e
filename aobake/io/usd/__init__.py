"""USD input (the optional extra ``aobake[usd]``): a stage composed by Pixar's own library (usd-core),
read into a glTF document held in memory, as FBX is, plus a ``UsdSource`` that tells the USD writer
(``output.usd``) where each baked vertex came from.

What is composed is what USD composes: sublayers, references, payloads (all loaded), inherits,
specializes, the variants as selected (the file's, or ``variants``: ``{set: selection}`` for every prim
that has that set, through the session layer), instanceable prims (their instance proxies are walked) and
point instancers (each instance of each prototype mesh expanded, its mask honoured).  Prims that are
inactive, invisible, or of purpose proxy or guide are skipped with their children.

Each ``UsdGeom.Mesh`` becomes one glTF node (its world transform at the default time, then the stage's
``metersPerUnit`` and ``upAxis`` turned into glTF's metres and +Y up, as FBX units are) and one glTF mesh
with a primitive per material: the faces of each ``materialBind`` GeomSubset, and the rest with the mesh's
own binding.  Polygons are fan-triangulated (holes skipped, ``leftHanded`` meshes wound back).
Corners are welded into glTF vertices by their point and their face-varying values (every texCoord2f
primvar, ``st`` first, as TEXCOORD_n with v flipped to glTF's v down; the authored normals,
``primvars:normals`` before ``normals``; a non-constant ``displayColor`` as COLOR_0).  Subdivision meshes
are baked at their control cage (their authored normals ignored, as USD says), skinned meshes at their
bind pose (the points as authored).  Bound UsdPreviewSurface materials become glTF materials with their
diffuse colour, opacity (below 1 or an opacity map: alpha-blended, so not an occluder), metallic and
roughness values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib

from aobake.core.errors import LoadError
from aobake.io.gltf import Document
from aobake.io.usd.meshes import MeshReader
from aobake.io.usd.source import UsdMesh, UsdPrimitive, UsdSource, mesh_notes
from aobake.io.usd.stage import INSTALL, open_stage, pxr_modules, selections

__all__ = ["INSTALL", "USD_SUFFIXES", "UsdMesh", "UsdPrimitive", "UsdSource", "open_stage", "pxr_modules",
           "read_usd"]

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # (x, y, z) -> (x, z, -y)


def read_usd(path: Path, variants: dict[str, str] | None = None) -> tuple[Document, UsdSource]:
    """``path`` as a glTF document (one buffer, as a GLB's) and what the USD writer needs to know of it."""
    from pxr import Usd, UsdGeom

    stage = open_stage(path, variants)
    up = str(UsdGeom.GetStageUpAxis(stage))
    meters = float(UsdGeom.GetStageMetersPerUnit(stage))
    if not np.isfinite(meters) or meters <= 0:
        raise LoadError(f"{path}: metersPerUnit is {meters}, not a positive number")
    to_scene = np.diag([meters, meters, meters, 1.0]) @ (Z_UP_TO_Y_UP if up == "Z" else np.eye(4))
    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator="aobake (USD composed by usd-core)"))
    doc = Document(gltf=gltf, buffers=[], path=path)
    gltf.scenes = [pygltflib.Scene(nodes=[])]
    gltf.scene = 0
    reader = MeshReader(path, doc, to_scene)
    walked = 0
    it = iter(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    for prim in it:
        walked += 1
        image = UsdGeom.Imageable(prim)
        if image and (image.GetVisibilityAttr().Get() == UsdGeom.Tokens.invisible or
                      image.GetPurposeAttr().Get() in (UsdGeom.Tokens.proxy, UsdGeom.Tokens.guide)):
            it.PruneChildren()
            continue
        if prim.IsA(UsdGeom.PointInstancer):
            reader.instancer(prim)
            it.PruneChildren()  # its prototypes are drawn only where it places them
        elif prim.IsA(UsdGeom.Mesh):
            world = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
            reader.mesh(prim, world.T)
    if not reader.meshes:
        raise LoadError(f"{path}: the stage holds no UsdGeom.Mesh to bake ({walked} prims composed, none "
                        f"a visible render mesh)")
    reader.notes.extend(mesh_notes(reader.meshes))
    doc.buffers = [bytes(doc.new_data)]
    gltf.buffers = [pygltflib.Buffer(byteLength=len(doc.new_data))]
    for view in gltf.bufferViews:
        view.buffer = 0
    doc.new_data = bytearray()
    default = stage.GetDefaultPrim()
    return doc, UsdSource(path, tuple(reader.meshes), up, meters, selections(stage),
                          tuple(sorted((variants or {}).items())), tuple(reader.notes), walked,
                          str(default.GetPath()) if default else None)
