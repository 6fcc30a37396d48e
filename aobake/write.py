"""Stage 5, write: put per-vertex AO into the output file, atomically.

glTF in -> glTF out (.glb or .gltf): the input document is edited, not
re-exported.  Per-vertex AO encodings (``BakeSettings.encoding``):

- ``color``: COLOR_0 = AO grey (float VEC3/VEC4).  Shown by every viewer, but it
  multiplies base colour, so it also darkens direct light.  An existing
  COLOR_0 is kept in the next free COLOR_n and, by default, multiplied by AO.
- ``uv``: AO in a spare TEXCOORD_n as (u, 0.5), and the material's
  occlusionTexture points at a 256x1 grey ramp with a linear, clamped sampler
  on that set: standards-clean, indirect light only.  Replaces an existing
  occlusionTexture of those materials (reported).
- ``attribute``: ``_OCCLUSION`` float SCALAR: exact, for pipelines; viewers ignore it.

A mesh used by several nodes gets one copy per extra node (the new mesh shares
every accessor but the AO one), because each instance sees different
surroundings.  New data goes into one new buffer (.gltf: ``<stem>.aobake.bin``
beside the output; .glb: appended to the binary chunk).  Files are written to
temporaries in the output folder and renamed only when all are complete.

Other input -> .glb/.gltf built from the world-space scene, or .ply with vertex
colours (uchar RGBA) and a float ``ao`` property.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pygltflib

from .errors import OutputError
from .gltf import ELEMENT_ARRAY_BUFFER, Document
from .load import Scene
from .settings import BakeSettings

OUTPUT_SUFFIXES = (".glb", ".gltf", ".ply")
RAMP_WIDTH = 256
GENERATOR_NOTE = "aobake"


@dataclass(frozen=True)
class Written:
    """What the writer produced: the files (final paths) and how the document changed."""

    files: tuple[Path, ...]
    changes: tuple[str, ...]
    warnings: tuple[str, ...]


def check_output(input_path: Path, output_path: Path, texture: bool = False) -> None:
    """Refuse bad output paths before any expensive stage."""
    input_path, output_path = Path(input_path), Path(output_path)
    if output_path.suffix.lower() not in OUTPUT_SUFFIXES:
        raise OutputError(f"{output_path}: unsupported output type {output_path.suffix or '(none)'!r}; "
                          f"pick one of {', '.join(OUTPUT_SUFFIXES)}")
    if texture and output_path.suffix.lower() == ".ply":
        raise OutputError(f"{output_path}: a texture bake writes glTF (the image is wired in as the "
                          f"occlusionTexture): pick a .glb or .gltf output")
    if output_path.resolve() == input_path.resolve() or (
            output_path.exists() and input_path.exists() and os.path.samefile(output_path, input_path)):
        raise OutputError(f"{output_path}: output is the input file; aobake never overwrites its input, "
                          f"pick another output path")
    check_folder(output_path)


def check_folder(path: Path) -> None:
    """Refuse a file path whose folder is missing or read-only, or that is a folder."""
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise OutputError(f"{path}: output folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{path}: output folder {str(folder)!r} is not writable")
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give an output file name")


def write_output(scene: Scene, ao: np.ndarray, output: Path, settings: BakeSettings,
                 normals: np.ndarray | None = None) -> Written:
    """Write per-vertex ``ao`` (V,) for ``scene`` to ``output``; returns what was written."""
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix == ".ply":
        return commit_files({output: _ply_bytes(scene, ao)}, (), (), [scene.source])
    if scene.document is not None:
        doc, parts = copy.deepcopy(scene.document), scene.parts  # the loaded document stays as read
    else:
        doc, parts = document_from_scene(scene, normals)
    changes, warnings = encode_vertex_ao(doc, parts, ao, settings)
    files, extra_warnings = gltf_files(doc, scene.source, output)
    protected = [scene.source] + external_files(scene.document, scene.source)
    return commit_files(files, tuple(changes), tuple(warnings) + tuple(extra_warnings), protected)


# -- glTF encodings ----------------------------------------------------------

def encode_vertex_ao(doc: Document, parts, ao: np.ndarray, settings: BakeSettings):
    """Add AO for every part (glTF node/mesh/primitive) to ``doc``; returns (changes, warnings)."""
    gltf = doc.gltf
    changes: list[str] = []
    warnings: list[str] = []
    mesh_owner: dict[int, int] = {}    # original mesh -> first node that keeps it
    node_mesh: dict[int, int] = {}     # node -> mesh index it uses after instancing copies
    for part in parts:
        if part.node in node_mesh:
            continue
        if part.mesh not in mesh_owner:
            mesh_owner[part.mesh] = part.node
            node_mesh[part.node] = part.mesh
        else:
            clone = copy.deepcopy(gltf.meshes[part.mesh])
            clone.name = f"{clone.name or 'mesh'}.ao{len(gltf.meshes)}"
            gltf.meshes.append(clone)
            gltf.nodes[part.node].mesh = len(gltf.meshes) - 1
            node_mesh[part.node] = len(gltf.meshes) - 1
            changes.append(f"node {part.node} now uses mesh {len(gltf.meshes) - 1}, a copy of instanced "
                           f"mesh {part.mesh} (shares all accessors but AO)")
    ramp = None
    material_variants: dict[tuple[int | None, int], int] = {}
    for part in parts:
        values = np.clip(ao[part.vertex_offset: part.vertex_offset + part.vertex_count], 0, 1).astype(np.float32)
        prim = gltf.meshes[node_mesh[part.node]].primitives[part.primitive]
        attrs = prim.attributes
        if settings.encoding == "attribute":
            setattr(attrs, "_OCCLUSION", doc.add_accessor(values))
        elif settings.encoding == "color":
            _encode_color(doc, part, prim, values, settings, warnings)
        else:
            if ramp is None:
                ramp = _add_ramp_texture(doc)
            k = part.texcoords
            u = (values * (RAMP_WIDTH - 1) + 0.5) / RAMP_WIDTH
            uv = np.column_stack([u, np.full_like(u, 0.5)]).astype(np.float32)
            setattr(attrs, f"TEXCOORD_{k}", doc.add_accessor(uv))
            key = (prim.material, k)
            if key not in material_variants:
                material_variants[key] = occlusion_material(doc, prim.material, ramp, k, material_variants,
                                                            changes, warnings)
            prim.material = material_variants[key]
    changes.append(f"vertex AO written as {settings.encoding} on {len(parts)} primitive instance(s)")
    return changes, warnings


def _encode_color(doc, part, prim, values, settings, warnings):
    attrs = prim.attributes
    existing = getattr(attrs, "COLOR_0", None)
    if existing is None:
        setattr(attrs, "COLOR_0", doc.add_accessor(np.repeat(values[:, None], 3, axis=1)))
        return
    if settings.existing_color == "error":
        raise OutputError(f"{part.name} already has COLOR_0; set existing_color to 'multiply' or 'replace' "
                          f"(--existing-color), or use another --encoding")
    old = doc.accessor(existing).astype(np.float64)
    free = 1
    while getattr(attrs, f"COLOR_{free}", None) is not None:
        free += 1
    setattr(attrs, f"COLOR_{free}", existing)
    rgb = old[:, :3] * values[:, None] if settings.existing_color == "multiply" else \
        np.repeat(values[:, None], 3, axis=1)
    new = np.column_stack([rgb, old[:, 3]]) if old.shape[1] == 4 else rgb
    setattr(attrs, "COLOR_0", doc.add_accessor(new.astype(np.float32)))
    warnings.append(f"{part.name}: existing COLOR_0 {settings.existing_color}d with AO; "
                    f"the original is kept as COLOR_{free}")


def _add_ramp_texture(doc: Document) -> int:
    from .image import encode_png

    ramp = (np.arange(RAMP_WIDTH, dtype=np.float64) / (RAMP_WIDTH - 1))[None, :]
    view = doc.add_buffer_view(encode_png(ramp, bits=8), target=None)
    gltf = doc.gltf
    gltf.images.append(pygltflib.Image(bufferView=view, mimeType="image/png", name="aobake_ao_ramp"))
    gltf.samplers.append(pygltflib.Sampler(magFilter=9729, minFilter=9729, wrapS=33071, wrapT=33071))
    gltf.textures.append(pygltflib.Texture(source=len(gltf.images) - 1, sampler=len(gltf.samplers) - 1,
                                           name="aobake_ao_ramp"))
    return len(gltf.textures) - 1


def occlusion_material(doc, material, texture, texcoord, variants, changes, warnings) -> int:
    """The material index whose occlusionTexture is ``texture`` on ``texcoord``, made from ``material``.

    A material that primitives need on two different UV sets is copied for the second.
    """
    gltf = doc.gltf
    if material is None:
        base = pygltflib.Material(name="aobake_default", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness())
    else:
        base = gltf.materials[material]
    used_by_other_set = any(m == material for (m, k) in variants if k != texcoord)
    if material is not None and not used_by_other_set:
        target_index, target = material, base
    else:
        target = copy.deepcopy(base)
        target.name = f"{base.name or 'material'}.ao{texcoord}"
        gltf.materials.append(target)
        target_index = len(gltf.materials) - 1
        if material is not None:
            changes.append(f"material {material} copied to {target_index} for primitives whose AO is on "
                           f"TEXCOORD_{texcoord}")
    if target.occlusionTexture is not None and material is not None and not used_by_other_set:
        warnings.append(f"material {material} {base.name or ''}: its occlusionTexture was replaced by the baked AO")
    target.occlusionTexture = pygltflib.OcclusionTextureInfo(index=texture, texCoord=texcoord)
    return target_index


# -- glTF files --------------------------------------------------------------

def gltf_files(doc: Document, source: Path, output: Path, new_files: dict[Path, bytes] | None = None):
    """Serialise doc for ``output``; copy external resources it needs beside it.

    ``new_files``: files the writer made that the document names (images beside the output).
    """
    gltf = doc.gltf
    files: dict[Path, bytes] = dict(new_files or {})
    warnings: list[str] = []
    is_glb = output.suffix.lower() == ".glb"
    same_folder = source.parent.resolve() == output.parent.resolve()
    # New data becomes its own buffer, index -1 until placed.
    if doc.new_data:
        gltf.buffers.append(pygltflib.Buffer(byteLength=len(doc.new_data)))
        doc.buffers.append(bytes(doc.new_data))
        for view in gltf.bufferViews:
            if view.buffer == -1:
                view.buffer = len(gltf.buffers) - 1
        doc.new_data = bytearray()
    if is_glb:
        _merge_buffers(doc)  # a GLB holds one binary chunk
        gltf.set_binary_blob(doc.buffers[0] if doc.buffers else b"")
    else:
        stem = output.stem
        for i, buf in enumerate(gltf.buffers):
            if buf.uri is None:
                name = f"{stem}.bin" if i == 0 else f"{stem}.aobake.bin"
                buf.uri = name
                files[output.parent / name] = doc.buffers[i]
    # External resources named by relative URIs must resolve beside the output.
    for kind, items in (("buffer", gltf.buffers), ("image", gltf.images)):
        for item in items:
            uri = getattr(item, "uri", None)
            if not uri or uri.startswith("data:") or (output.parent / unquote(uri)) in files:
                continue
            src = source.parent / unquote(uri)
            if same_folder:
                continue
            if ".." in Path(unquote(uri)).parts or Path(unquote(uri)).is_absolute():
                item.uri = Path(unquote(uri)).name
            dst = output.parent / unquote(item.uri)
            try:
                files[dst] = src.read_bytes()
            except OSError:
                if kind == "buffer":
                    raise OutputError(f"{source}: buffer file {uri!r} can't be read to copy it beside the output")
                warnings.append(f"image {uri!r} is missing beside the input; its URI is kept as it was")
    if is_glb:
        files[output] = b"".join(gltf.save_to_bytes())
    else:
        files[output] = gltf.gltf_to_json().encode("utf-8")
    return files, warnings


def _merge_buffers(doc: Document) -> None:
    """Pack every buffer (GLB chunk, external, data URI) into buffer 0, the GLB chunk; bytes are kept."""
    gltf = doc.gltf
    if not gltf.buffers:
        return
    combined = bytearray()
    offsets = []
    for data in doc.buffers:
        combined.extend(b"\0" * ((-len(combined)) % 8))
        offsets.append(len(combined))
        combined.extend(data)
    for view in gltf.bufferViews:
        view.byteOffset = (view.byteOffset or 0) + offsets[view.buffer]
        view.buffer = 0
    extras = gltf.buffers[0].extras
    gltf.buffers = [pygltflib.Buffer(byteLength=len(combined), extras=extras)]
    doc.buffers = [bytes(combined)]


def document_from_scene(scene: Scene, normals: np.ndarray | None):
    """A new glTF document with one mesh and node per part of a non-glTF scene, and its parts.

    Positions, probe normals and the file's UVs (TEXCOORD_0) are kept; OBJ materials are not.
    """
    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator=GENERATOR_NOTE))
    doc = Document(gltf=gltf, buffers=[], path=scene.source)
    gltf.scenes.append(pygltflib.Scene(nodes=[]))
    gltf.scene = 0
    has_uvs = []
    for i, part in enumerate(scene.parts):
        sl = slice(part.vertex_offset, part.vertex_offset + part.vertex_count)
        faces = scene.faces[part.face_offset: part.face_offset + part.face_count] - part.vertex_offset
        attrs = pygltflib.Attributes(POSITION=doc.add_accessor(scene.vertices[sl].astype(np.float32), minmax=True))
        if normals is not None:
            # Vertices no triangle uses (or only zero-area ones) carry a zero
            # probe normal; glTF requires unit normals, and these are never seen.
            unit = normals[sl].copy()
            unit[np.linalg.norm(unit, axis=1) < 0.5] = (0.0, 1.0, 0.0)
            attrs.NORMAL = doc.add_accessor(unit.astype(np.float32))
        uv = scene.part_texcoords(part, 0)
        has_uv = uv is not None and bool(np.isfinite(uv).all())
        if has_uv:
            attrs.TEXCOORD_0 = doc.add_accessor(uv.astype(np.float32))
        has_uvs.append(has_uv)
        indices = doc.add_accessor(faces.astype(np.uint32).ravel(), target=ELEMENT_ARRAY_BUFFER)
        gltf.meshes.append(pygltflib.Mesh(name=part.name, primitives=[
            pygltflib.Primitive(attributes=attrs, indices=indices, mode=4)]))
        gltf.nodes.append(pygltflib.Node(name=part.name, mesh=i))
        gltf.scenes[0].nodes.append(i)
    parts = tuple(dataclasses.replace(p, node=i, mesh=i, primitive=0, texcoords=int(has_uvs[i]))
                  for i, p in enumerate(scene.parts))
    return doc, parts


def _ply_bytes(scene: Scene, ao: np.ndarray) -> bytes:
    import trimesh

    grey = np.round(np.clip(ao, 0, 1) * 255).astype(np.uint8)
    colours = np.column_stack([grey, grey, grey, np.full_like(grey, 255)])
    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    mesh.visual.vertex_colors = colours
    mesh.vertex_attributes["ao"] = np.clip(ao, 0, 1).astype(np.float32)
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary")


# -- atomic commit -----------------------------------------------------------

def external_files(doc: Document | None, source: Path) -> list[Path]:
    """The files an input glTF names by URI (buffers, images): never to be overwritten."""
    if doc is None:
        return []
    uris = [getattr(item, "uri", None) for item in list(doc.gltf.buffers) + list(doc.gltf.images)]
    return [source.parent / unquote(u) for u in uris if u and not u.startswith("data:")]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def commit_files(files: dict[Path, bytes], changes=(), warnings=(), protected=()) -> Written:
    """Write every file to a temporary beside it, then rename all; on failure leave nothing.

    A destination that is one of the ``protected`` files (the input and what it
    references) is refused before anything is written.
    """
    guarded = {Path(p).resolve() for p in protected}
    for final in files:
        if Path(final).resolve() in guarded:
            raise OutputError(f"{final}: writing it would overwrite an input file; pick another output name "
                              f"or folder")
    temps: list[tuple[Path, Path]] = []
    mode = 0o666 & ~_umask()
    try:
        for final, data in files.items():
            final.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
            temps.append((Path(tmp), final))
            os.chmod(tmp, mode)  # mkstemp makes 0600; an output gets the usual permissions
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        for tmp, final in temps:
            os.replace(tmp, final)
    except OSError as exc:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        raise OutputError(f"can't write {exc.filename or 'output'}: {exc.strerror or exc}") from None
    return Written(tuple(files), tuple(changes), tuple(warnings))
