"""USD files the tests write themselves with usd-core: a glTF asset re-authored as USD (the second route
into the baker, for its oracle: the same AO whichever way the asset arrives), and small stages that carry
one composition or mesh feature each."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.io.load import load_scene, node_world_matrices

Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # glTF's (x, y, z) as a Z-up stage's (x, -z, y)


def gltf_to_usd(source: Path, target: Path, up: str = "Y", meters: float = 1.0, quads: bool = False) -> Path:
    """``source`` (glTF) written as a USD stage: one Xform + Mesh per node and primitive (``xformOp:transform``
    its world matrix, local points, vertex normals and st), a UsdPreviewSurface material per glTF material
    bound to it; ``up`` "Z" and ``meters`` author the same geometry in a Z-up stage of that unit."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, Vt

    scene = load_scene(source)
    doc = scene.document
    worlds = node_world_matrices(doc)
    stage = Usd.Stage.CreateNew(str(target))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, meters)
    root = UsdGeom.Xform.Define(stage, "/asset")
    stage.SetDefaultPrim(root.GetPrim())
    convert = np.eye(4)
    convert[:3, :3] = (Z_UP if up == "Z" else np.eye(3)) / meters
    materials = {}
    for m, material in enumerate(doc.gltf.materials):
        path = f"/asset/Materials/m{m}"
        mat = UsdShade.Material.Define(stage, path)
        shader = UsdShade.Shader.Define(stage, path + "/surface")
        shader.CreateIdAttr("UsdPreviewSurface")
        colour = (material.pbrMetallicRoughness.baseColorFactor or [1, 1, 1, 1])[:3] \
            if material.pbrMetallicRoughness else [1, 1, 1]
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*map(float, colour)))
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        materials[m] = mat
    for k, part in enumerate(scene.parts):
        prim_gltf = doc.gltf.meshes[part.mesh].primitives[part.primitive]
        xform = UsdGeom.Xform.Define(stage, f"/asset/n{k}")
        world = convert @ worlds[part.node]
        xform.AddTransformOp().Set(Gf.Matrix4d(world.T.tolist()))  # USD: row vectors
        mesh = UsdGeom.Mesh.Define(stage, f"/asset/n{k}/mesh")
        points = doc.accessor(prim_gltf.attributes.POSITION).astype(np.float32)
        faces = scene.part_faces(part)
        faces = faces[:, ::-1] if part.flipped else faces
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
        if quads and len(faces) % 2 == 0:  # pairs of triangles as one polygon where they share an edge
            counts, indices = _polygons(faces)
        else:
            counts, indices = np.full(len(faces), 3), faces.ravel()
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        api = UsdGeom.PrimvarsAPI(mesh)
        if prim_gltf.attributes.NORMAL is not None:
            normals = doc.accessor(prim_gltf.attributes.NORMAL).astype(np.float32)
            mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        for t in range(part.texcoords):
            uv = doc.accessor(getattr(prim_gltf.attributes, f"TEXCOORD_{t}")).astype(np.float32)
            st = api.CreatePrimvar("st" if t == 0 else f"st{t}", Sdf.ValueTypeNames.TexCoord2fArray,
                                   UsdGeom.Tokens.vertex)
            st.Set(Vt.Vec2fArray.FromNumpy(np.column_stack([uv[:, 0], 1 - uv[:, 1]]).astype(np.float32)))
        if prim_gltf.material is not None:
            UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(materials[prim_gltf.material])
    stage.GetRootLayer().Save()
    return target


def _polygons(faces: np.ndarray):
    """Consecutive triangle pairs (a, b, c), (a, c, d) as quads (a, b, c, d); others stay triangles."""
    counts, indices = [], []
    i = 0
    while i < len(faces):
        a = faces[i]
        b = faces[i + 1] if i + 1 < len(faces) else None
        if b is not None and b[0] == a[0] and b[1] == a[2]:
            counts.append(4)
            indices.extend([a[0], a[1], a[2], b[2]])
            i += 2
        else:
            counts.append(3)
            indices.extend(a)
            i += 1
    return np.asarray(counts), np.asarray(indices)


def box(stage, path: str, lo, hi, scheme: str = "none", left_handed: bool = False):
    """A closed box of quads (outward, as its orientation says), with faceVarying st (each face its own
    island, so no two faces share a corner's st)."""
    from pxr import Sdf, UsdGeom, Vt

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    points = lo + corners * (hi - lo)
    quads = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
    if left_handed:
        quads = quads[:, ::-1]
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * 6))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(quads.ravel().astype(np.int32)))
    if scheme is not None:
        mesh.CreateSubdivisionSchemeAttr(scheme)
    if left_handed:
        mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                 UsdGeom.Tokens.faceVarying)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    cells = np.array([[i % 3, i // 3] for i in range(6)], np.float32)
    st.Set(Vt.Vec2fArray.FromNumpy(((0.05 + 0.9 * square[None] + cells[:, None]) / 3).reshape(-1, 2).astype(np.float32)))
    return mesh


def new_stage(path: Path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/world")
    stage.SetDefaultPrim(root.GetPrim())
    return stage
