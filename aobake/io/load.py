"""Stage 1, load: any supported file -> one world-space triangle ``Scene``.

glTF scenes are flattened through their node hierarchy (FBX files too, read
into a glTF document by ``fbx``, and USD stages, composed by usd-core into one by ``usd``); OBJ, PLY, STL and OFF
load through trimesh (plus a decoder for PLY ``tristrips``, which trimesh
alone reads as a point cloud), plain OBJ files through ``objread`` (the same
result, without trimesh's 0.3 s import).  Every world vertex remembers the source part
(glTF node + mesh + primitive, or trimesh geometry) and its index there, so the
writer can put AO back where it came from.  The conventions of what it
returns are ``scene.Scene``'s.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from aobake.core.errors import InvalidMeshError, LoadError
from aobake.core.settings import INPUT_SUFFIXES
from aobake.io.gltf import Document, node_local_matrix, open_document
from aobake.io.objread import read_plain_obj
from aobake.io.scene import Part, Scene
from aobake.io.usd import USD_SUFFIXES

GLTF_SUFFIXES = (".gltf", ".glb")
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off")
SUPPORTED_SUFFIXES = INPUT_SUFFIXES


def load_scene(path: str | Path, variants: dict[str, str] | None = None) -> Scene:
    """Load ``path`` (glTF/GLB, FBX, USD, OBJ, PLY, STL, OFF) into a world-space ``Scene``; ``variants``: a USD
    stage's variant selections, {set: selection} on every prim with that set."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.exists():
        raise LoadError(f"{path}: file not found")
    if path.is_dir():
        raise LoadError(f"{path}: is a folder, not a file")
    if suffix in GLTF_SUFFIXES:
        scene = _load_gltf(path)
    elif suffix == ".fbx":
        scene = _load_fbx(path)
    elif suffix in USD_SUFFIXES:
        scene = _load_usd(path, variants)
    elif suffix in MESH_SUFFIXES:
        scene = _load_mesh_file(path, suffix[1:])
    else:
        raise LoadError(f"{path}: unsupported file type {suffix or '(none)'!r}; "
                        f"supported: {', '.join(SUPPORTED_SUFFIXES)}")
    if len(scene.faces) == 0:
        raise InvalidMeshError(f"{path}: holds no triangles to bake (points or lines only, or empty)")
    used = scene.vertices[scene.used]
    if not np.isfinite(used).all():
        bad = int((~np.isfinite(used).all(axis=1)).sum())
        raise InvalidMeshError(f"{path}: {bad} vertices used by triangles have NaN or infinite coordinates")
    if scene.diagonal <= 0:
        raise InvalidMeshError(f"{path}: all triangles collapse to one point (zero-size bounding box)")
    return scene


# -- glTF ------------------------------------------------------------------

MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES",
              5: "TRIANGLE_STRIP", 6: "TRIANGLE_FAN"}


def _load_gltf(path: Path, doc: Document | None = None) -> Scene:
    """A glTF file's scene, or that of a document read from another format (FBX)."""
    doc = open_document(path) if doc is None else doc
    gltf = doc.gltf
    verts, norms, faces, parts, warnings = [], [], [], [], []
    n_verts = n_faces = 0
    skipped: dict[str, int] = {}
    for node_index, world in _walk_nodes(doc):
        node = gltf.nodes[node_index]
        if node.mesh is None:
            continue
        if not 0 <= node.mesh < len(gltf.meshes):
            raise LoadError(f"{path}: node {node_index} points at missing mesh {node.mesh}")
        mesh = gltf.meshes[node.mesh]
        for prim_index, prim in enumerate(mesh.primitives):
            mode = 4 if prim.mode is None else prim.mode
            if mode not in (4, 5, 6):
                skipped[MODE_NAMES.get(mode, str(mode))] = skipped.get(MODE_NAMES.get(mode, str(mode)), 0) + 1
                continue
            attrs = prim.attributes
            if attrs.POSITION is None:
                raise LoadError(f"{path}: mesh {node.mesh} primitive {prim_index} has no POSITION")
            pos = doc.accessor(attrs.POSITION).astype(np.float64)
            if pos.shape[1] != 3:
                raise LoadError(f"{path}: mesh {node.mesh} primitive {prim_index} POSITION is not VEC3")
            count = len(pos)
            for name, index in vars(attrs).items():
                if isinstance(index, int) and 0 <= index < len(gltf.accessors) and \
                        gltf.accessors[index].count != count:
                    raise LoadError(f"{path}: mesh {node.mesh} primitive {prim_index} attribute {name} has "
                                    f"{gltf.accessors[index].count} elements but POSITION has {count}")
                if isinstance(index, int) and not 0 <= index < len(gltf.accessors):
                    raise LoadError(f"{path}: mesh {node.mesh} primitive {prim_index} attribute {name} "
                                    f"points at missing accessor {index}")
            idx = (doc.accessor(prim.indices).ravel().astype(np.int64) if prim.indices is not None
                   else np.arange(count, dtype=np.int64))
            if idx.size and (idx.min() < 0 or idx.max() >= count):
                raise LoadError(f"{path}: mesh {node.mesh} primitive {prim_index} has indices outside its "
                                f"{count} vertices (max {int(idx.max())})")
            tri = triangulate_mode(idx, mode)
            nrm = (doc.accessor(attrs.NORMAL).astype(np.float64) if attrs.NORMAL is not None
                   else np.full_like(pos, np.nan))
            if nrm.shape != pos.shape:
                raise LoadError(f"{path}: mesh {node.mesh} primitive {prim_index} NORMAL count differs from POSITION")
            linear = world[:3, :3]
            flipped = bool(np.linalg.det(linear) < 0)
            pos_w = pos @ linear.T + world[:3, 3]
            nrm_w = _transform_normals(nrm, linear)
            if flipped:
                tri = tri[:, ::-1]
            material = gltf.materials[prim.material] if prim.material is not None and \
                0 <= prim.material < len(gltf.materials) else None
            n_uv = 0
            while getattr(attrs, f"TEXCOORD_{n_uv}", None) is not None:
                n_uv += 1
            label = f"node {node_index}" + (f" {node.name!r}" if node.name else "") + \
                    f" / mesh {node.mesh}" + (f" {mesh.name!r}" if mesh.name else "") + f" / primitive {prim_index}"
            parts.append(Part(node_index, node.mesh, prim_index, label, n_verts, count, n_faces, len(tri),
                              bool(material and material.doubleSided), n_uv, flipped,
                              material=prim.material if material is not None else None,
                              alpha_mode=(material.alphaMode or "OPAQUE") if material else "OPAQUE",
                              unlit=bool(material and "KHR_materials_unlit" in (material.extensions or {}))))
            if attrs.NORMAL is not None:
                bad = int((~np.isfinite(nrm_w).all(axis=1)).sum())
                if bad:
                    warnings.append(f"{label}: {bad} normal(s) zero or not finite: recomputed from the faces")
            verts.append(pos_w)
            norms.append(nrm_w)
            faces.append(tri + n_verts)
            n_verts += count
            n_faces += len(tri)
    for mode, k in skipped.items():
        warnings.append(f"skipped {k} {mode} primitive(s): only triangles can be baked")
    return _assemble(path, path.suffix.lower()[1:], verts, norms, faces, parts, warnings, doc)


def _load_fbx(path: Path) -> Scene:
    from aobake.io.fbx import read_fbx

    return _load_gltf(path, read_fbx(path))


def _load_usd(path: Path, variants: dict[str, str] | None) -> Scene:
    from aobake.io.usd import read_usd

    doc, source = read_usd(path, variants)
    scene = _load_gltf(path, doc)
    parts = tuple(dataclasses.replace(p, name=source.part_label(p.mesh, p.primitive)) for p in scene.parts)
    return dataclasses.replace(scene, format="usd", usd=source, parts=parts, warnings=scene.warnings + source.notes)


def node_world_matrices(doc: Document) -> dict[int, np.ndarray]:
    """{node index: its 4 x 4 world matrix} for every node reachable from the default scene."""
    return dict(_walk_nodes(doc))


def _walk_nodes(doc: Document):
    """Yield (node index, world matrix) for every node reachable from the default scene."""
    gltf = doc.gltf
    if gltf.scenes:
        scene_index = gltf.scene if gltf.scene is not None and 0 <= gltf.scene < len(gltf.scenes) else 0
        roots = list(gltf.scenes[scene_index].nodes or [])
    else:  # no scenes: every node that is nobody's child is a root
        children = {c for n in gltf.nodes for c in (n.children or [])}
        roots = [i for i in range(len(gltf.nodes)) if i not in children]
    stack = [(r, np.eye(4)) for r in reversed(roots)]
    seen: set[int] = set()
    while stack:
        index, parent = stack.pop()
        if not 0 <= index < len(gltf.nodes):
            raise LoadError(f"{doc.path}: scene refers to missing node {index}")
        if index in seen:
            raise LoadError(f"{doc.path}: node {index} appears twice in the hierarchy (cycle or shared child)")
        seen.add(index)
        world = parent @ node_local_matrix(gltf.nodes[index])
        yield index, world
        for child in reversed(gltf.nodes[index].children or []):
            stack.append((child, world))


def triangulate_mode(idx: np.ndarray, mode: int) -> np.ndarray:
    """Triangles (T, 3) of a glTF index list in TRIANGLES, TRIANGLE_STRIP or TRIANGLE_FAN mode.

    Triangles that repeat an index (strip restarts, padding) are dropped.
    """
    if mode == 4:
        tri = idx[: len(idx) - len(idx) % 3].reshape(-1, 3)
    elif mode == 5:
        if len(idx) < 3:
            return np.zeros((0, 3), np.int64)
        i = np.arange(len(idx) - 2)
        odd = (i % 2).astype(bool)
        a, b, c = idx[i], idx[i + 1], idx[i + 2]
        tri = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    elif mode == 6:
        if len(idx) < 3:
            return np.zeros((0, 3), np.int64)
        i = np.arange(1, len(idx) - 1)
        tri = np.stack([idx[i], idx[i + 1], np.full_like(i, idx[0])], axis=1)
    else:
        raise ValueError(f"mode {mode} is not a triangle mode")
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    return np.ascontiguousarray(tri[keep])


def _transform_normals(normals: np.ndarray, linear: np.ndarray) -> np.ndarray:
    try:
        inv_t = np.linalg.inv(linear).T
    except np.linalg.LinAlgError:
        return np.full_like(normals, np.nan)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # bad rows become NaN, then recomputed
        out = normals @ inv_t.T
        out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out


# -- OBJ / PLY / STL / OFF through trimesh (plain OBJ files without it) ------

def _load_mesh_file(path: Path, fmt: str) -> Scene:
    plain = read_plain_obj(path) if fmt == "obj" else None
    geometries = ([(plain.name, plain.vertices, plain.faces, plain.normals, plain.uv, None)] if plain
                  else _trimesh_geometries(path, fmt))
    verts, norms, faces, parts, warnings, uvs = [], [], [], [], [], []
    n_verts = n_faces = 0
    for name, pos, tri, nrm, uv, transform in geometries:
        nrm = np.full_like(pos, np.nan) if nrm is None else nrm
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise LoadError(f"{path}: vertex positions are not 3D (read as {pos.shape[-1]} coordinates each): "
                            f"a damaged or mislabelled file")
        if nrm.shape != pos.shape:
            nrm = np.full_like(pos, np.nan)  # normals that don't match the vertices are not used
        if tri.size and (tri.min() < 0 or tri.max() >= len(pos)):
            raise LoadError(f"{path}: faces refer to vertices outside the {len(pos)} in the file")
        if transform is not None and not np.allclose(transform, np.eye(4)):
            pos = pos @ transform[:3, :3].T + transform[:3, 3]
            nrm = _transform_normals(nrm, transform[:3, :3])
        parts.append(Part(None, None, None, str(name), n_verts, len(pos), n_faces, len(tri), False,
                          int(uv is not None)))
        verts.append(pos)
        norms.append(nrm)
        # OBJ/PLY UVs have v up; glTF's (and aobake's) v points down the image.
        uvs.append(np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]) if uv is not None else np.full((len(pos), 2), np.nan))
        faces.append(tri + n_verts)
        n_verts += len(pos)
        n_faces += len(tri)
    scene = _assemble(path, fmt, verts, norms, faces, parts, warnings, None)
    if any(p.texcoords for p in parts):
        scene = dataclasses.replace(scene, uv0=np.concatenate(uvs))
    return scene


def _trimesh_geometries(path: Path, fmt: str):
    """(name, positions, triangles, normals or None, uv or None, 4x4 transform) of each geometry trimesh
    reads from ``path``."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:
        raise LoadError(f"{path}: can't be read as {fmt.upper()} ({type(exc).__name__}: {exc})") from None
    for node_name in loaded.graph.nodes_geometry:
        transform, geom_name = loaded.graph[node_name]
        geom = loaded.geometry[geom_name]
        if isinstance(geom, trimesh.Trimesh):
            pos = np.asarray(geom.vertices, np.float64)
            tri = np.asarray(geom.faces, np.int64).reshape(-1, 3)
            # (the cache's own dict: ``in geom._cache`` first hashes the whole mesh, 0.15 s on 1.6M triangles)
            given = "vertex_normals" in getattr(geom._cache, "cache", geom._cache) and fmt != "stl"
            nrm = np.asarray(geom.vertex_normals, np.float64) if given else None
            uv = getattr(geom.visual, "uv", None)
            uv = np.asarray(uv, np.float64) if uv is not None and len(uv) == len(pos) else None
        elif isinstance(geom, trimesh.PointCloud) and fmt == "ply":
            pos = np.asarray(geom.vertices, np.float64)
            tri = _ply_tristrips(geom.metadata.get("_ply_raw", {}), len(pos), path)
            nrm = uv = None
        else:
            continue
        yield geom_name, pos, tri, nrm, uv, np.asarray(transform, np.float64)


def _ply_tristrips(raw: dict, n_vertices: int, path: Path) -> np.ndarray:
    """Decode a PLY ``tristrips`` element (strips separated by -1) into triangles."""
    element = raw.get("tristrips")
    if element is None:
        return np.zeros((0, 3), np.int64)
    data = element.get("data")
    strips = []
    if isinstance(data, dict):  # trimesh keeps list properties by name
        data = data.get("vertex_indices", next(iter(data.values()), []))
    rows = np.atleast_1d(data)
    while rows.dtype.names:  # structured: (vertex_indices: (count, values)) -> values
        rows = rows[rows.dtype.names[-1]]
    for row in rows:
        values = np.asarray(row, np.int64).ravel()
        cuts = np.flatnonzero(values < 0)
        for seg in np.split(values, cuts):
            seg = seg[seg >= 0]
            if len(seg) >= 3:
                strips.append(triangulate_mode(seg, 5))
    return np.concatenate(strips) if strips else np.zeros((0, 3), np.int64)


def _assemble(path, fmt, verts, norms, faces, parts, warnings, doc) -> Scene:
    if not parts:
        empty = np.zeros((0, 3))
        return Scene(empty, empty.copy(), np.zeros((0, 3), np.int64), (), path, fmt, doc, tuple(warnings))
    return Scene(
        vertices=np.concatenate(verts),
        normals=np.concatenate(norms),
        faces=np.concatenate(faces).astype(np.int64),
        parts=tuple(parts),
        source=path,
        format=fmt,
        document=doc,
        warnings=tuple(warnings),
    )
