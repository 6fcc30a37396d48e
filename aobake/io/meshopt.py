"""EXT_meshopt_compression (and its ratified twin KHR_meshopt_compression): bufferViews whose bytes are
meshoptimizer's vertex or index codec, decoded and encoded by meshoptimizer's own C++ through the
``meshopt`` binding (PyPI; meshoptimizer 1.3 vendored).  A compressed view's plain bytes live in a
*fallback* buffer that holds no data (``Document`` reads it as empty); decoding gives every view its plain
bytes again and drops the fallback buffers (``compression.repack``).
"""

from __future__ import annotations

import numpy as np
import pygltflib

from aobake.core.errors import LoadError, OutputError
from aobake.io.compression import add_extension, codec, drop_extension, repack
from aobake.io.gltf import ARRAY_BUFFER, COMPONENT_DTYPES, ELEMENT_ARRAY_BUFFER, TYPE_SIZES, Document, is_fallback
from aobake.io.gltf import MESHOPT as NAMES

MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
FILTERS = ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR")


def decode(doc: Document) -> None:
    """Every meshopt-compressed bufferView decoded in place; the extensions and fallback buffers dropped."""
    meshopt = codec("meshopt", f"{doc.path}: reading meshopt-compressed buffers", LoadError)

    gltf = doc.gltf
    replaced: dict[int, bytes] = {}
    for i, view in enumerate(gltf.bufferViews):
        name = next((n for n in NAMES if n in (view.extensions or {})), None)
        if name is None:
            continue
        ext = view.extensions[name]
        where = f"{doc.path}: bufferView {i} ({name})"
        try:
            source, offset, length = int(ext["buffer"]), int(ext.get("byteOffset", 0)), int(ext["byteLength"])
            count, stride, mode = int(ext["count"]), int(ext["byteStride"]), ext.get("mode", "ATTRIBUTES")
            mode_filter = ext.get("filter", "NONE")
        except (KeyError, TypeError, ValueError):
            raise LoadError(f"{where}: its extension lacks buffer, byteLength, count or byteStride") from None
        if mode not in MODES or mode_filter not in FILTERS:
            raise LoadError(f"{where}: unknown mode {mode!r} or filter {mode_filter!r}")
        if not 0 <= source < len(doc.buffers) or offset < 0 or offset + length > len(doc.buffers[source]):
            raise LoadError(f"{where}: its compressed bytes {offset}..{offset + length} lie outside buffer "
                            f"{source} (a truncated file?)")
        if count * stride != view.byteLength:
            raise LoadError(f"{where}: count {count} x byteStride {stride} is not the view's byteLength "
                            f"{view.byteLength}")
        data = doc.buffers[source][offset: offset + length]
        try:
            plain = meshopt.decode_gltf_buffer(data, count, stride, mode, mode_filter)
        except Exception as exc:  # the decoder says only that the data is malformed
            raise LoadError(f"{where}: its data can't be decoded ({exc}): a truncated or damaged file") from None
        plain = np.asarray(plain)
        if mode != "ATTRIBUTES":
            plain = plain.astype("<u2" if stride == 2 else "<u4")
        replaced[i] = plain.tobytes()
        view.extensions = {k: v for k, v in view.extensions.items() if k != name}
    for name in NAMES:
        drop_extension(doc, name)
    fallback = {i for i, buf in enumerate(gltf.buffers) if is_fallback(buf)}
    for i, view in enumerate(gltf.bufferViews):
        if view.buffer in fallback and i not in replaced:
            raise LoadError(f"{doc.path}: bufferView {i} reads a meshopt fallback buffer but is not compressed")
    repack(doc, replaced)
    doc.compression = doc.compression + ("meshopt",)


def encode(doc: Document) -> None:
    """The vertex attribute and index bufferViews of every mesh encoded with EXT_meshopt_compression (the
    plain bytes in a fallback buffer of no data, as gltfpack and glTF-Transform write them); attributes are
    kept lossless (no filters), so what the bake wrote reads back bit for bit."""
    meshopt = codec("meshopt", "--compress meshopt", OutputError)

    gltf = doc.gltf
    repack(doc, {})  # one buffer, views in order
    modes: dict[int, str] = {}
    for mesh in gltf.meshes:
        for prim in mesh.primitives:
            accessors = [a for a in vars(prim.attributes).values() if isinstance(a, int)]
            accessors += [a for target in prim.targets or [] for a in dict(target).values() if isinstance(a, int)]
            for a in accessors:
                _claim(gltf, a, "ATTRIBUTES", modes)
            if prim.indices is not None:
                _claim(gltf, prim.indices, "TRIANGLES" if prim.mode in (None, 4) else "INDICES", modes)
    if not modes or not doc.buffers:
        return
    old, blob, fallback = doc.buffers[0], bytearray(), 0
    for i, view in enumerate(gltf.bufferViews):
        offset = view.byteOffset or 0
        data = old[offset: offset + view.byteLength]
        packed = _encoded(gltf, i, data, modes.get(i), meshopt)
        blob.extend(b"\0" * ((-len(blob)) % 8))
        if packed is None:
            view.byteOffset = len(blob)
            blob.extend(data)
            continue
        ext, payload = packed
        ext["byteOffset"] = len(blob)
        blob.extend(payload)
        fallback += (-fallback) % 8
        view.extensions = {**(view.extensions or {}), NAMES[0]: ext}
        view.buffer, view.byteOffset = 1, fallback
        fallback += view.byteLength
    doc.buffers = [bytes(blob), b""]
    gltf.buffers = [pygltflib.Buffer(byteLength=len(blob), extras=gltf.buffers[0].extras),
                    pygltflib.Buffer(byteLength=fallback, extensions={NAMES[0]: {"fallback": True}})]
    add_extension(doc, NAMES[0])


def _encoded(gltf, view: int, data: bytes, mode: str | None, meshopt):
    """(the view's extension, its compressed bytes), or None where it stays plain (not a mesh's, or a
    layout the codec doesn't take: a stride not a multiple of 4, mixed element sizes, a bad triangle count)."""
    if mode is None:
        return None
    stride = gltf.bufferViews[view].byteStride or _element_size(gltf, view)
    if not stride or len(data) % stride or (mode == "ATTRIBUTES" and (stride % 4 or stride > 256)):
        return None
    count = len(data) // stride
    if mode == "ATTRIBUTES":
        rows = np.frombuffer(data, np.uint8).reshape(count, stride)
    elif stride in (2, 4) and not (mode == "TRIANGLES" and count % 3):
        rows = np.frombuffer(data, "<u2" if stride == 2 else "<u4")
    else:
        return None
    payload = meshopt.encode_gltf_buffer(rows, mode)
    return {"buffer": 0, "byteOffset": 0, "byteLength": len(payload), "byteStride": stride, "count": count,
            "mode": mode}, payload


def _claim(gltf, accessor: int, mode: str, modes: dict[int, str]) -> None:
    acc = gltf.accessors[accessor]
    if acc.bufferView is not None and acc.sparse is None:
        view = gltf.bufferViews[acc.bufferView]
        if view.target in (None, ARRAY_BUFFER if mode == "ATTRIBUTES" else ELEMENT_ARRAY_BUFFER):
            modes.setdefault(acc.bufferView, mode)


def _element_size(gltf, view: int) -> int | None:
    sizes = {COMPONENT_DTYPES[a.componentType].itemsize * TYPE_SIZES[a.type]
             for a in gltf.accessors if a.bufferView == view}
    return sizes.pop() if len(sizes) == 1 else None
