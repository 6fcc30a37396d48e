"""USD meshes into glTF primitives: each ``UsdGeom.Mesh`` (and each instance a PointInstancer places) one glTF
node and mesh, a primitive per material, its corners welded into vertices by their point and face-varying
values (``aobake.io.usd`` says what is read)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib

from aobake.core.errors import LoadError
from aobake.io.gltf import ELEMENT_ARRAY_BUFFER, Document
from aobake.io.marks import marked
from aobake.io.usd.materials import occlusion_map, preview_material
from aobake.io.usd.source import UsdMesh, UsdPrimitive


@dataclass
class MeshReader:
    """Adds meshes to the document, one node and glTF mesh each."""

    path: Path
    doc: Document
    to_scene: np.ndarray
    meshes: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    materials: dict = field(default_factory=dict)  # material path (or None) -> glTF material index
    textures: dict = field(default_factory=dict)  # resolved image path -> glTF texture index

    def instancer(self, prim) -> None:
        """Every instance of every prototype mesh of a PointInstancer, as a mesh of its own."""
        from pxr import Usd, UsdGeom

        inst = UsdGeom.PointInstancer(prim)
        time = Usd.TimeCode.Default()
        protos = inst.GetPrototypesRel().GetTargets()
        ids = inst.GetProtoIndicesAttr().Get(time)
        if not protos or ids is None:
            return
        xforms = inst.ComputeInstanceTransformsAtTime(time, time)
        mask = np.asarray(inst.ComputeMaskAtTime(time) or [True] * len(ids), bool)
        here = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time))
        stage = prim.GetStage()
        for k, proto_path in enumerate(protos):
            root = stage.GetPrimAtPath(proto_path)
            if not root:
                self.notes.append(f"{prim.GetPath()}: prototype {proto_path} does not exist: skipped")
                continue
            root_world = np.asarray(UsdGeom.Xformable(root).ComputeLocalToWorldTransform(time))
            for child in Usd.PrimRange(root, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
                if child.IsA(UsdGeom.PointInstancer):
                    self.notes.append(f"{child.GetPath()}: a point instancer inside another's prototype is "
                                      f"not expanded")
                    continue
                if not child.IsA(UsdGeom.Mesh):
                    continue
                # the mesh in its prototype root's frame, then each instance's transform, then the instancer's
                rel = np.asarray(UsdGeom.Xformable(child).ComputeLocalToWorldTransform(time)) @ \
                    np.linalg.inv(root_world)
                for i in np.flatnonzero((np.asarray(ids) == k) & mask):
                    world = rel @ np.asarray(xforms[int(i)]) @ here
                    self.mesh(child, world.T, instancer=str(prim.GetPath()), label=f"instance {i}")

    def mesh(self, prim, world: np.ndarray, instancer: str | None = None, label: str | None = None) -> None:
        """One mesh prim (``world``: its points to the stage's world, glTF's column convention)."""
        from pxr import Usd, UsdGeom, UsdShade, UsdSkel

        mesh = UsdGeom.Mesh(prim)
        where = f"{self.path}: {prim.GetPath()}"
        time = Usd.TimeCode.Default()
        points = _value(mesh.GetPointsAttr(), np.float64)
        counts = _value(mesh.GetFaceVertexCountsAttr(), np.int64)
        indices = _value(mesh.GetFaceVertexIndicesAttr(), np.int64)
        if points is None or counts is None or indices is None or not len(counts):
            self.notes.append(f"{prim.GetPath()}: a mesh without points or faces: skipped")
            return
        points = points.reshape(-1, 3)
        if counts.sum() != len(indices) or (counts < 0).any():
            raise LoadError(f"{where}: faceVertexCounts add up to {int(counts.sum())} corners but "
                            f"faceVertexIndices holds {len(indices)}")
        if len(indices) and (indices.min() < 0 or indices.max() >= len(points)):
            raise LoadError(f"{where}: faceVertexIndices refer to points outside its {len(points)}")
        scheme = str(mesh.GetSubdivisionSchemeAttr().Get() or "catmullClark")
        holes = _value(mesh.GetHoleIndicesAttr(), np.int64)
        keep = counts >= 3
        if holes is not None and len(holes):
            keep[holes[(holes >= 0) & (holes < len(counts))]] = False
        tri_corner, tri_face = fan_triangles(counts, keep)
        if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
            tri_corner = tri_corner[:, ::-1]
        face_of_corner = np.repeat(np.arange(len(counts)), counts)
        columns = [indices[:, None].astype(np.float64)]  # what welds corners: the point, then each value
        pv_api = UsdGeom.PrimvarsAPI(prim)
        uv_names, uvs = [], []
        primvars = sorted(pv_api.GetPrimvarsWithValues(), key=lambda p: (p.GetPrimvarName() != "st",
                                                                          p.GetPrimvarName()))
        for pv in primvars:
            kind = str(pv.GetTypeName().scalarType)
            if pv.GetTypeName().role != "TextureCoordinate" and not (kind.startswith("float2") and
                                                                    pv.GetPrimvarName().startswith("st")):
                continue
            values = _corner_values(pv, time, counts, indices, face_of_corner, where, self.notes)
            if values is not None:
                uv = values.reshape(len(indices), -1)[:, :2].astype(np.float64)
                uv_names.append(str(pv.GetPrimvarName()))
                uvs.append(np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]))
                columns.append(uvs[-1])
        normals = None
        if scheme == "none":
            given = pv_api.GetPrimvar("normals")
            if given and given.HasValue():
                normals = _corner_values(given, time, counts, indices, face_of_corner, where, self.notes)
            elif mesh.GetNormalsAttr().HasValue():
                normals = _attr_corner_values(mesh.GetNormalsAttr().Get(time), mesh.GetNormalsInterpolation(),
                                              counts, indices, face_of_corner, where, self.notes)
            if normals is not None:
                normals = normals.reshape(len(indices), 3).astype(np.float64)
                columns.append(normals)
        colours = None
        shown = pv_api.GetPrimvar("displayColor")
        if shown and shown.HasValue() and shown.GetInterpolation() != UsdGeom.Tokens.constant:
            colours = _corner_values(shown, time, counts, indices, face_of_corner, where, self.notes)
            if colours is not None:
                colours = colours.reshape(len(indices), 3).astype(np.float64)
                columns.append(colours)
        baked = None
        earlier = pv_api.GetPrimvar("ao")
        if earlier and earlier.HasValue():
            baked = _corner_values(earlier, time, counts, indices, face_of_corner, where, self.notes)
            baked = None if baked is None else baked.reshape(len(indices), -1)[:, 0]
        keys = np.column_stack(columns + ([baked[:, None]] if baked is not None else []))
        welded, corner_vertex_all = _unique_rows(keys)
        per_point = len(welded) == len(np.unique(indices))
        # the materials: each materialBind subset's faces, then the faces of none
        subsets = UsdShade.MaterialBindingAPI(prim).GetMaterialBindSubsets()
        face_owner = np.full(len(counts), -1)
        pieces = []
        for s, subset in enumerate(subsets):
            faces = _value(subset.GetIndicesAttr(), np.int64)
            faces = faces[(faces >= 0) & (faces < len(counts))] if faces is not None else np.zeros(0, np.int64)
            face_owner[faces[face_owner[faces] < 0]] = s
            bound = UsdShade.MaterialBindingAPI(subset.GetPrim()).ComputeBoundMaterial()[0]
            pieces.append((s, str(bound.GetPath()) if bound else None, str(subset.GetPath())))
        own = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        pieces.append((-1, str(own.GetPath()) if own else None, None))
        gltf = self.doc.gltf
        primitives, records = [], []
        first = np.zeros(len(welded), np.int64)
        first[corner_vertex_all[::-1]] = np.arange(len(indices))[::-1]  # a corner of each welded vertex
        for owner, material, subset in pieces:
            tris = np.flatnonzero(face_owner[tri_face] == owner)
            if not len(tris):
                continue
            corners = np.unique(tri_corner[tris])
            local = np.full(len(indices), -1)
            local_vertices, local_index = np.unique(corner_vertex_all[corners], return_inverse=True)
            local[corners] = local_index.ravel()
            rows = first[local_vertices]
            attrs = pygltflib.Attributes(POSITION=self.doc.add_accessor(points[indices[rows]].astype(np.float32),
                                                                        minmax=True))
            if normals is not None:
                n = normals[rows]
                with np.errstate(invalid="ignore", divide="ignore"):
                    n = n / np.linalg.norm(n, axis=1, keepdims=True)
                attrs.NORMAL = self.doc.add_accessor(np.nan_to_num(n, nan=0.0).astype(np.float32))
            for k, uv in enumerate(uvs):
                setattr(attrs, f"TEXCOORD_{k}", self.doc.add_accessor(uv[rows].astype(np.float32)))
            if colours is not None:
                attrs.COLOR_0 = self.doc.add_accessor(np.clip(colours[rows], 0, 1).astype(np.float32))
            tri = local[tri_corner[tris]].astype(np.uint32)
            if baked is not None:  # an earlier bake's primvars:ao, as a viewer reads it (aobake preview)
                attrs._OCCLUSION = self.doc.add_accessor(np.clip(baked[rows], 0, 1).astype(np.float32))
            primitives.append(pygltflib.Primitive(
                attributes=attrs, mode=4, material=self._material(prim.GetStage(), material, uv_names),
                indices=self.doc.add_accessor(tri.ravel(), target=ELEMENT_ARRAY_BUFFER)))
            records.append(UsdPrimitive(corners, local[corners].astype(np.int64), tri_corner[tris], indices[rows],
                                        material, subset))
        name = str(prim.GetPath()) + (f" ({label})" if label else "")
        gltf.meshes.append(pygltflib.Mesh(name=name, primitives=primitives))
        world = self.to_scene @ world
        gltf.nodes.append(pygltflib.Node(name=name, mesh=len(gltf.meshes) - 1,
                                         matrix=None if np.allclose(world, np.eye(4), rtol=0, atol=0) else
                                         [float(v) for v in world.T.ravel()]))
        gltf.scenes[0].nodes.append(len(gltf.nodes) - 1)
        root = None
        if prim.IsInstanceProxy():
            root = prim
            while root and not root.IsInstance():
                root = root.GetParent()
            root = str(root.GetPath()) if root else None
        skinned = prim.HasAPI(UsdSkel.BindingAPI)
        self.meshes.append(UsdMesh(str(prim.GetPath()), len(indices), len(points), tuple(records),
                                   tuple(uv_names), per_point, root, instancer, scheme, skinned, world))

    def _material(self, stage, path: str | None, uv_names: list[str]) -> int | None:
        """The glTF material of a bound USD material (made once per path), with the occlusion map its
        UsdPreviewSurface reads, if any (``uv_names``: the st sets of the mesh first bound to it)."""
        if path in self.materials:
            return self.materials[path]
        gltf = self.doc.gltf
        material = preview_material(stage, path)
        found = occlusion_map(stage, path)
        if found is not None and found[1] in uv_names:
            data, varname, ours, where = found
            if where not in self.textures:  # one image read by several materials (an atlas) stays one
                view = self.doc.add_buffer_view(data)
                mime = "image/png" if data[:4] == b"\x89PNG" else "image/jpeg"
                gltf.images.append(pygltflib.Image(bufferView=view, mimeType=mime))
                gltf.textures.append(pygltflib.Texture(source=len(gltf.images) - 1))
                self.textures[where] = len(gltf.textures) - 1
            info = pygltflib.OcclusionTextureInfo(index=self.textures[where], texCoord=uv_names.index(varname))
            material.occlusionTexture = marked(info) if ours else info
        gltf.materials.append(material)
        self.materials[path] = len(gltf.materials) - 1
        return self.materials[path]


def fan_triangles(counts: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(tri_corner (T, 3) corner numbers, tri_face (T,)): the kept polygons fan-triangulated from their
    first corner, in order."""
    starts = np.cumsum(counts) - counts
    faces = np.flatnonzero(keep)
    per = counts[faces] - 2
    tri_face = np.repeat(faces, per)
    k = np.arange(len(tri_face)) - np.repeat(np.cumsum(per) - per, per)
    base = starts[tri_face]
    return np.stack([base, base + k + 1, base + k + 2], axis=1).astype(np.int64), tri_face


def _value(attr, dtype):
    """An attribute's value at the default time (or its first time sample) as a numpy array, or None."""
    from pxr import Usd

    if not attr:
        return None
    got = attr.Get(Usd.TimeCode.Default())
    if got is None and attr.GetNumTimeSamples():
        got = attr.Get(Usd.TimeCode.EarliestTime())
    return None if got is None else np.asarray(got, dtype)


def _corner_values(pv, time, counts, indices, face_of_corner, where, notes):
    """A primvar's values at every corner (its indices applied), or None with a note if it doesn't fit."""
    values = pv.ComputeFlattened(time)
    if values is None:
        return None
    return _attr_corner_values(values, pv.GetInterpolation(), counts, indices, face_of_corner,
                               f"{where} primvar {pv.GetPrimvarName()}", notes, named=True)


def _attr_corner_values(values, interpolation, counts, indices, face_of_corner, where, notes, named=False):
    from pxr import UsdGeom

    values = np.asarray(values, np.float64)
    values = values.reshape(len(values), -1) if values.ndim else values.reshape(1, 1)
    need = {UsdGeom.Tokens.constant: 1, UsdGeom.Tokens.uniform: len(counts),
            UsdGeom.Tokens.vertex: indices.max() + 1 if len(indices) else 0,
            UsdGeom.Tokens.varying: indices.max() + 1 if len(indices) else 0,
            UsdGeom.Tokens.faceVarying: len(indices)}.get(interpolation)
    if need is None or len(values) < need:
        notes.append(f"{where if named else where + ' normals'}: {len(values)} {interpolation} value(s), too few "
                     f"for its mesh: not used")
        return None
    if interpolation == UsdGeom.Tokens.constant:
        return np.repeat(values[:1], len(indices), axis=0)
    if interpolation == UsdGeom.Tokens.uniform:
        return values[face_of_corner]
    if interpolation in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
        return values[indices]
    return values[: len(indices)]


def _unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unique rows, each row's index among them), rows compared bit for bit."""
    keys = np.ascontiguousarray(np.where(keys == 0, 0.0, keys))  # -0.0 welds with 0.0
    packed = keys.view(np.dtype((np.void, keys.dtype.itemsize * keys.shape[1]))).ravel()
    _, first, inverse = np.unique(packed, return_index=True, return_inverse=True)
    return keys[first], inverse.ravel()
