"""Writing glTF documents: the files of an edited document (one new buffer), and a document built from
a bare ``Scene`` (non-glTF input written as glTF)."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pygltflib

from aobake.core import registry
from aobake.core.errors import OutputError
from aobake.io.gltf import ELEMENT_ARRAY_BUFFER, MESHOPT, Document, is_fallback
from aobake.io.scene import Scene

GENERATOR_NOTE = "aobake"


def gltf_files(doc: Document, source: Path, output: Path, new_files: dict[Path, bytes] | None = None,
               compress: str = "auto"):
    """Serialise doc for ``output``; copy external resources it needs beside it.

    ``new_files``: files the writer made that the document names (images beside the output).
    ``compress``: the geometry's compression ("auto": what the input had, ``Document.compression``).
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
    codec = (doc.compression[-1] if doc.compression else "none") if compress == "auto" else compress
    fallback = None
    if codec != "none":
        try:
            trial = copy.deepcopy(doc)  # (the JSON; bytes are shared) a codec that fails leaves doc as it was
            registry.load(registry.COMPRESSION, codec).encode(trial)
            doc, gltf = trial, trial.gltf
            warnings += compressed_note(doc, codec)
        except OutputError as exc:  # the input's compression is kept where it can be: here it can't
            if compress != "auto":
                raise
            warnings.append(f"written uncompressed: {exc}")
        # a meshopt fallback buffer holds no bytes: it stays out of the GLB chunk and gets no file
        fallback = next((i for i, b in enumerate(gltf.buffers) if is_fallback(b)), None)
    if fallback is not None:
        fallback = (gltf.buffers.pop(fallback), doc.buffers.pop(fallback))[0]
    if is_glb:
        _merge_buffers(doc)  # a GLB holds one binary chunk
        if fallback is not None:
            gltf.buffers.append(fallback)
            for view in gltf.bufferViews:
                if is_fallback_view(view):
                    view.buffer = 1
        gltf.set_binary_blob(doc.buffers[0] if doc.buffers else b"")
    else:
        stem = output.stem
        if fallback is not None:
            gltf.buffers.append(fallback)
            doc.buffers.append(b"")
        taken = {unquote(b.uri) for b in gltf.buffers if b.uri} | {unquote(im.uri) for im in gltf.images if im.uri}
        for i, buf in enumerate(gltf.buffers):
            if buf.uri is None and not is_fallback(buf):
                # (a name no other buffer has: a re-bake of a .gltf that adds data wrote its new buffer over
                # the first bake's o.aobake.bin, which another buffer still named, and the file was broken)
                name = next(n for n in (f"{stem}.bin" if i == 0 else None, f"{stem}.aobake.bin",
                                        *(f"{stem}.aobake{k}.bin" for k in range(2, len(gltf.buffers) + 2)))
                            if n is not None and n not in taken)
                taken.add(name)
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
    if is_glb and fallback is not None:  # (pygltflib's GLB writer would pack the fallback buffer into the chunk)
        files[output] = _glb(gltf.gltf_to_json().encode("utf-8"), doc.buffers[0])
    elif is_glb:
        files[output] = b"".join(gltf.save_to_bytes())
    else:
        files[output] = gltf.gltf_to_json().encode("utf-8")
    return files, warnings


def is_fallback_view(view: pygltflib.BufferView) -> bool:
    """A meshopt-compressed bufferView (its plain bytes stand in a fallback buffer)."""
    return any(name in (view.extensions or {}) for name in MESHOPT)


def compressed_note(doc: Document, codec: str) -> list[str]:
    """One line where ``--compress`` left meshes plain (what the codec can't hold), else none."""
    if codec != "draco":
        return []
    plain = [m for m, mesh in enumerate(doc.gltf.meshes) for p in mesh.primitives
             if "KHR_draco_mesh_compression" not in (p.extensions or {})]
    if not plain:
        return []
    return [f"--compress draco: {len(plain)} primitive(s) written uncompressed (Draco holds indexed triangle "
            f"lists; e.g. mesh {plain[0]})"]


def _glb(text: bytes, blob: bytes) -> bytes:
    """A GLB container: the JSON chunk (space-padded) and the binary chunk (zero-padded), 4-byte aligned."""
    text += b" " * ((-len(text)) % 4)
    blob += b"\0" * ((-len(blob)) % 4)
    body = len(text).to_bytes(4, "little") + b"JSON" + text + len(blob).to_bytes(4, "little") + b"BIN\0" + blob
    return b"glTF" + (2).to_bytes(4, "little") + (12 + len(body)).to_bytes(4, "little") + body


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
        if is_fallback_view(view):  # (the codec's bytes sit in buffer 0, which the codec left alone)
            continue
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
