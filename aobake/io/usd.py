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

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib

from aobake.core.errors import LoadError
from aobake.io.gltf import ELEMENT_ARRAY_BUFFER, Document
from aobake.io.marks import marked

INSTALL = "pip install 'aobake[usd]' (usd-core)"
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # (x, y, z) -> (x, z, -y)


@dataclass(frozen=True)
class UsdPrimitive:
    """One glTF primitive of a USD mesh: a material's faces.

    corners:        (c,) int64 the mesh's face-vertex (corner) numbers this primitive's faces hold.
    corner_vertex:  (c,) int64 the primitive's vertex each of those corners became.
    triangles:      (T, 3) int64 the corner numbers of the primitive's triangles, in the glTF primitive's
                    order and winding.
    vertex_point:   (n,) int64 the mesh point each of the primitive's vertices came from.
    material:       the bound material's prim path, or None.
    subset:         the GeomSubset's path, or None for the faces of no subset.
    """

    corners: np.ndarray
    corner_vertex: np.ndarray
    triangles: np.ndarray
    vertex_point: np.ndarray
    material: str | None
    subset: str | None


@dataclass(frozen=True)
class UsdMesh:
    """One ``UsdGeom.Mesh`` as the stage composed it (one glTF mesh and node of the document).

    path:          the composed prim path (an instance proxy's, under an instanceable prim).
    corners:       its face-vertex count (the length of a faceVarying primvar).
    points:        its point count (the length of a vertex primvar).
    primitives:    its glTF primitives, in order.
    uv_names:      the primvar each TEXCOORD_n came from.
    per_point:     every point became vertices of one normal and one UV per set: AO can be written with
                   vertex interpolation.
    instance_root: the instanceable prim above it, whose instancing a layer that writes on it turns off.
    instancer:     the PointInstancer that expands it (a USD layer can't carry per-instance AO), or None.
    subdivision:   its subdivisionScheme ("none" for a polygon mesh).
    skinned:       it carries a UsdSkel binding (baked at its bind pose).
    world:         (4, 4) its point-to-scene transform (glTF column-vector convention, metres, +Y up).
    """

    path: str
    corners: int
    points: int
    primitives: tuple[UsdPrimitive, ...]
    uv_names: tuple[str, ...]
    per_point: bool
    instance_root: str | None
    instancer: str | None
    subdivision: str
    skinned: bool
    world: np.ndarray


@dataclass(frozen=True)
class UsdSource:
    """What the USD writer needs to know of a USD input: its meshes (indexed by glTF mesh), the stage's units,
    the variant selections it was composed with, and what the reader noticed, in words."""

    path: Path
    meshes: tuple[UsdMesh, ...]
    up_axis: str
    meters_per_unit: float
    variants: tuple[tuple[str, str, str], ...]  # (prim path, variant set, selection)
    asked_variants: tuple[tuple[str, str], ...] = ()
    notes: tuple[str, ...] = ()
    prims: int = 0  # composed prims walked
    default_prim: str | None = None

    def part_label(self, mesh: int, primitive: int) -> str:
        """A readable name of a glTF primitive of the document: its mesh prim, and its subset or material."""
        record = self.meshes[mesh].primitives[primitive]
        where = f"subset {record.subset.rsplit('/', 1)[-1]}" if record.subset else \
            f"material {record.material}" if record.material else "no material"
        return f"{self.meshes[mesh].path} ({where})"

    def describe(self) -> dict:
        """For ``aobake info``: units, variants, the meshes and what became of them."""
        return {"up_axis": self.up_axis, "meters_per_unit": self.meters_per_unit, "prims": self.prims,
                "default_prim": self.default_prim,
                "variants": [{"prim": p, "set": s, "selection": v} for p, s, v in self.variants],
                "meshes": [{"path": m.path, "points": m.points, "faces_corners": m.corners,
                            "uv_sets": list(m.uv_names), "subdivision": m.subdivision, "skinned": m.skinned,
                            "instanced": m.instance_root or m.instancer,
                            "materials": sorted({p.material or "(none)" for p in m.primitives})}
                           for m in self.meshes]}


def pxr_modules():
    """usd-core's modules, or a ``LoadError`` saying how to install them."""
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, UsdSkel, Vt  # noqa: F401
    except ImportError:
        return None
    import pxr

    return pxr


def tf_message(exc: Exception) -> str:
    """The messages of a ``Tf.ErrorException``, without the C++ locations."""
    found = re.findall(r"(?:^|\n)\s*Error in '[^']*' at line \d+ in file [^:]+ : '(.*?)'(?=\n|$)", str(exc), re.S)
    return "; ".join(m.strip() for m in found) or str(exc).strip()


def open_stage(path: Path, variants: dict[str, str] | None = None):
    """``path`` composed into a ``Usd.Stage`` (payloads loaded), or a ``LoadError`` naming the layer and the
    problem: a layer that can't be read, a composition error (a missing reference, a cycle)."""
    pxr = pxr_modules()
    if pxr is None:
        raise LoadError(f"{path}: reading USD needs Pixar's USD library: {INSTALL}")
    Sdf, Tf, Usd = pxr.Sdf, pxr.Tf, pxr.Usd
    if path.stat().st_size == 0:
        raise LoadError(f"{path}: the file is empty")
    try:
        layer = Sdf.Layer.FindOrOpen(str(path))
        if layer is None:
            raise LoadError(f"{path}: can't be read as USD")
        session = Sdf.Layer.CreateAnonymous("aobake-session.usda")
        stage = Usd.Stage.Open(layer, session, Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise LoadError(f"{path}: can't be read as USD ({tf_message(exc)})") from None
    errors = stage.GetCompositionErrors()
    if errors:
        first = str(errors[0]).strip().replace("\n", " ")
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise LoadError(f"{path}: the stage does not compose: {first}{more}")
    if variants:
        _select_variants(stage, session, variants, path)
    return stage


def _select_variants(stage, session, variants: dict[str, str], path: Path) -> None:
    """``{set: selection}`` on every prim that has that variant set, authored in the session layer (the
    files are not touched); a set no prim has, or a selection it doesn't offer, is an error."""
    from pxr import Usd

    found: dict[str, int] = {name: 0 for name in variants}
    with Usd.EditContext(stage, session):
        changed = True
        while changed:  # a selection can bring in prims with variant sets of their own
            changed = False
            for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
                sets = prim.GetVariantSets()
                for name, choice in variants.items():
                    if not sets.HasVariantSet(name):
                        continue
                    vset = sets.GetVariantSet(name)
                    if choice not in vset.GetVariantNames():
                        raise LoadError(f"{path}: {prim.GetPath()} has no variant {choice!r} in its set {name!r} "
                                        f"(it has {', '.join(vset.GetVariantNames())})")
                    found[name] += 1
                    if vset.GetVariantSelection() != choice and not prim.IsInstanceProxy():
                        vset.SetVariantSelection(choice)
                        changed = True
    missing = [n for n, k in found.items() if not k]
    if missing:
        raise LoadError(f"{path}: no prim has a variant set named {', '.join(map(repr, missing))}")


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
    reader = _Reader(path, doc, to_scene)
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
    return doc, UsdSource(path, tuple(reader.meshes), up, meters, _selections(stage),
                          tuple(sorted((variants or {}).items())), tuple(reader.notes), walked,
                          str(default.GetPath()) if default else None)


def mesh_notes(meshes) -> list[str]:
    """What the bake makes of subdivision surfaces and skinned meshes, in words (for info and the report)."""
    notes = []
    for scheme in sorted({m.subdivision for m in meshes} - {"none"}):
        these = [m.path for m in meshes if m.subdivision == scheme]
        notes.append(f"{len(these)} mesh(es) are {scheme} subdivision surfaces (e.g. {these[0]}): baked at their "
                     f"control cage, with normals from the cage's faces (USD ignores a subdivision mesh's authored "
                     f"normals); subdivide them first for the limit surface's AO")
    skinned = [m.path for m in meshes if m.skinned]
    if skinned:
        notes.append(f"{len(skinned)} skinned mesh(es) (e.g. {skinned[0]}): baked at their bind pose (the points as "
                     f"authored; no animation applied)")
    return notes


def _selections(stage) -> tuple[tuple[str, str, str], ...]:
    """Every variant selection of the composed stage: (prim path, set, selection)."""
    from pxr import Usd

    out = []
    for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        sets = prim.GetVariantSets()
        for name in sets.GetNames():
            out.append((str(prim.GetPath()), name, sets.GetVariantSelection(name)))
    return tuple(out)


@dataclass
class _Reader:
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


def preview_material(stage, path: str | None) -> pygltflib.Material:
    """A glTF material standing for a USD material: its UsdPreviewSurface's diffuse colour, opacity (below 1,
    or an opacity map: alpha-blended), metallic and roughness values; a plain white dielectric otherwise."""
    from pxr import UsdShade

    colour, opacity, metallic, roughness, blend = [1.0, 1.0, 1.0], 1.0, 0.0, 1.0, False
    surface = None
    if path is not None:
        material = UsdShade.Material(stage.GetPrimAtPath(path))
        surface = preview_surface(material)
    if surface is not None:
        def value(name, default):
            given = surface.GetInput(name)
            if not given:
                return default, False
            if given.HasConnectedSource():
                return default, True
            got = given.Get()
            return (default if got is None else got), False

        c, _ = value("diffuseColor", (0.18, 0.18, 0.18))
        colour = [min(max(float(x), 0.0), 1.0) for x in c][:3]
        opacity, mapped = value("opacity", 1.0)
        blend = mapped or float(opacity) < 1.0
        metallic = float(value("metallic", 0.0)[0])
        roughness = float(value("roughness", 0.5)[0])
    return pygltflib.Material(
        name=path, alphaMode="BLEND" if blend else None,
        pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
            baseColorFactor=colour + [min(max(float(opacity), 0.0), 1.0)],
            metallicFactor=min(max(metallic, 0.0), 1.0), roughnessFactor=min(max(roughness, 0.0), 1.0)))


def occlusion_map(stage, path: str | None):
    """(image bytes, st primvar name, aobake's own, resolved path) of the UsdUVTexture a material's UsdPreviewSurface reads
    its occlusion from, or None: none, not a PNG or JPEG image, or no primvar reader on its st."""
    from pxr import Ar, UsdShade

    surface = preview_surface(UsdShade.Material(stage.GetPrimAtPath(path))) if path else None
    occlusion = surface.GetInput("occlusion") if surface is not None else None
    if not occlusion or not occlusion.HasConnectedSource():
        return None
    texture = UsdShade.Shader(occlusion.GetConnectedSource()[0].GetPrim())
    file = texture.GetInput("file").Get() if texture.GetInput("file") else None
    st = texture.GetInput("st")
    if texture.GetIdAttr().Get() != "UsdUVTexture" or file is None or not file.resolvedPath or \
            not st or not st.HasConnectedSource():
        return None
    reader = UsdShade.Shader(st.GetConnectedSource()[0].GetPrim())
    varname = reader.GetInput("varname").Get() if reader.GetInput("varname") else None
    asset = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(file.resolvedPath))
    data = bytes(asset.GetBuffer()) if asset else b""
    if not varname or not (data[:4] == b"\x89PNG" or data[:3] == b"\xff\xd8\xff"):
        return None
    return data, str(varname), texture.GetPrim().GetName() == "aobake_occlusion", str(file.resolvedPath)


def preview_surface(material):
    """The UsdPreviewSurface shader a material's surface output reads, or None."""
    from pxr import UsdShade

    if not material:
        return None
    source = material.ComputeSurfaceSource()
    shader = source[0] if isinstance(source, tuple) else source
    if not shader or UsdShade.Shader(shader.GetPrim()).GetIdAttr().Get() != "UsdPreviewSurface":
        return None
    return UsdShade.Shader(shader.GetPrim())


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
