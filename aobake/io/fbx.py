"""FBX input (the optional extra ``aobake[fbx]``): Assimp's FBX importer, through assimp_py, into a glTF
document held in memory, which then loads and writes as a GLB would.

What is kept: the node hierarchy with each node's transform (Assimp folds FBX pivots into helper nodes
named ``...$AssimpFbx$...``), meshes used by several nodes (one glTF mesh, instanced), per-corner normals,
every UV set (flipped to glTF's v-down convention), vertex colours (COLOR_n, from FBX's sRGB to glTF's
linear) and the materials' names,
each mesh split by material into primitives.  Polygons are triangulated by Assimp (ear clipping); lines
and points are skipped, as for glTF.  Materials become plain dielectrics (metallic 0, roughness 1) with
the FBX diffuse colour; a material whose opacity is below 1 is alpha-blended, so it casts no occlusion.

Coordinates are the file's as Assimp reads them, in metres: the node transforms exporters write for their
axis conversion are applied, and so is the file's unit (GlobalSettings' UnitScaleFactor, through Assimp's
global-scale step: Blender's default export, in centimetres with the geometry in Blender units, loads at
its true size; tests/test_fbx.py at three scale options), and so are the file's axis settings (UpAxis,
FrontAxis, CoordAxis and their signs: Blender's exports at five axis settings load in their source's
orientation).  ``fbx_settings`` reads those settings from the file itself, for ``aobake info``.

ufbx's Python binding (``ufbx`` 0.0.5 on PyPI) was tried first: it crashed the interpreter (SIGSEGV)
while iterating a scene's nodes and again at exit, which a batch tool can't risk.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib

from aobake.core.errors import LoadError
from aobake.io.gltf import ELEMENT_ARRAY_BUFFER, Document

INSTALL = "pip install 'aobake[fbx]' (assimp_py)"


def read_fbx(path: Path) -> Document:
    """``path`` as a glTF document (one buffer, as a GLB's), or a ``LoadError`` naming the problem."""
    try:
        import assimp_py
    except ImportError:
        raise LoadError(f"{path}: reading FBX needs the optional FBX reader: {INSTALL}") from None
    flags = (assimp_py.Process_Triangulate | assimp_py.Process_JoinIdenticalVertices
             | assimp_py.Process_SortByPType | assimp_py.Process_ValidateDataStructure
             | assimp_py.Process_GlobalScale)  # the file's UnitScaleFactor: scenes in metres, as glTF's
    if path.stat().st_size == 0:
        raise LoadError(f"{path}: the file is empty")
    try:
        found = assimp_py.import_file(str(path), flags)
    except Exception as exc:  # Assimp reports every parse failure as a RuntimeError with its reason
        raise LoadError(f"{path}: can't be read as FBX ({exc})".replace(f"'{path}'", "the file")) from None
    if found is None or found.root_node is None:
        raise LoadError(f"{path}: can't be read as FBX (Assimp returned no scene)")
    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator="aobake (FBX read by Assimp)"))
    doc = Document(gltf=gltf, buffers=[], path=path)
    gltf.materials = [_material(m) for m in found.materials or []]
    primitives = [_primitive(doc, mesh, len(gltf.materials)) for mesh in found.meshes or []]
    meshes: dict[tuple[int, ...], int] = {}  # the FBX meshes a node holds -> their glTF mesh (instancing)
    gltf.scenes = [pygltflib.Scene(nodes=[_node(doc, found.root_node, found.meshes, primitives, meshes)])]
    gltf.scene = 0
    _settle(doc)
    return doc


def _node(doc: Document, node, fbx_meshes, primitives, meshes: dict) -> int:
    """Add ``node`` and its children (depth first); returns its glTF index."""
    gltf = doc.gltf
    index = len(gltf.nodes)
    matrix = np.asarray(node.transformation, np.float64).reshape(4, 4)  # Assimp: row-major, column vectors
    gltf.nodes.append(pygltflib.Node(name=node.name or None))
    if not np.array_equal(matrix, np.eye(4)):
        gltf.nodes[index].matrix = [float(v) for v in matrix.T.ravel()]  # glTF: column-major
    held = tuple(i for i in node.mesh_indices if primitives[i] is not None)
    if held:
        if held not in meshes:
            meshes[held] = len(gltf.meshes)
            gltf.meshes.append(pygltflib.Mesh(name=fbx_meshes[held[0]].name or None,
                                              primitives=[primitives[i] for i in held]))
        gltf.nodes[index].mesh = meshes[held]
    children = [_node(doc, child, fbx_meshes, primitives, meshes) for child in node.children or []]
    gltf.nodes[index].children = children or None
    return index


def _primitive(doc: Document, mesh, n_materials: int) -> pygltflib.Primitive | None:
    """One FBX mesh (one material, after Assimp's split) as a triangle primitive; None for lines/points."""
    n, faces = mesh.num_vertices, mesh.num_faces
    indices = np.frombuffer(mesh.indices, np.uint32) if faces else np.zeros(0, np.uint32)
    if n == 0 or faces == 0 or len(indices) != 3 * faces:
        return None  # SortByPType gives each primitive type its own mesh: this one holds lines or points
    position = np.frombuffer(mesh.vertices, np.float32).reshape(n, 3)
    attrs = pygltflib.Attributes(POSITION=doc.add_accessor(position, minmax=True))
    if mesh.normals is not None:
        normal = np.frombuffer(mesh.normals, np.float32).reshape(n, 3).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        attrs.NORMAL = doc.add_accessor(np.nan_to_num(normal, nan=0.0).astype(np.float32))
    for k, (uv, width) in enumerate(zip(mesh.texcoords or [], mesh.num_uv_components or [])):
        uv = np.frombuffer(uv, np.float32).reshape(n, -1)[:, :2].astype(np.float64)
        setattr(attrs, f"TEXCOORD_{k}", doc.add_accessor(np.column_stack([uv[:, 0], 1 - uv[:, 1]])
                                                         .astype(np.float32)))
    for k, colour in enumerate(mesh.colors or []):
        rgba = np.frombuffer(colour, np.float32).reshape(n, 4).astype(np.float64)
        rgba[:, :3] = srgb_to_linear(rgba[:, :3])
        setattr(attrs, f"COLOR_{k}", doc.add_accessor(rgba.astype(np.float32)))
    material = mesh.material_index if 0 <= mesh.material_index < n_materials else None
    return pygltflib.Primitive(attributes=attrs, mode=4, material=material,
                               indices=doc.add_accessor(indices.copy(), target=ELEMENT_ARRAY_BUFFER))


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """FBX vertex colours are sRGB (as Blender, Maya and Max write and read them); glTF's COLOR_n linear."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _material(found: dict) -> pygltflib.Material:
    """A plain dielectric with the FBX material's name and diffuse colour."""
    colour = [float(c) for c in (found.get("COLOR_DIFFUSE") or (1.0, 1.0, 1.0))][:3]
    opacity = float(found.get("OPACITY", 1.0))
    opacity = opacity if np.isfinite(opacity) and 0 <= opacity <= 1 else 1.0
    colour = [min(max(c, 0.0), 1.0) if np.isfinite(c) else 1.0 for c in colour] + [opacity]
    return pygltflib.Material(name=found.get("NAME") or None, alphaMode="BLEND" if opacity < 1 else None,
                              pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                                  baseColorFactor=colour, metallicFactor=0.0, roughnessFactor=1.0))


def _settle(doc: Document) -> None:
    """Move what was added into buffer 0, as a GLB's binary chunk."""
    doc.buffers = [bytes(doc.new_data)]
    doc.gltf.buffers = [pygltflib.Buffer(byteLength=len(doc.new_data))]
    for view in doc.gltf.bufferViews:
        view.buffer = 0
    doc.new_data = bytearray()
