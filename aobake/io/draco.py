"""KHR_draco_mesh_compression: primitives whose attributes and indices are one Draco bitstream, decoded and
encoded by Google's Draco through DracoPy.  Each glTF attribute names its Draco attribute by unique id; the
accessors are the glTF's own (count, type, component type), filled from the decoded values.  Morph targets
are never in the bitstream (the extension leaves them plain accessors, the vertex order kept), so they read
as they are.
"""

from __future__ import annotations

import numpy as np
import pygltflib

from aobake.core.errors import LoadError, OutputError
from aobake.io.compression import add_extension, codec, as_component, drop_extension, repack
from aobake.io.gltf import ARRAY_BUFFER, COMPONENT_DTYPES, ELEMENT_ARRAY_BUFFER, FLOAT, TYPE_SIZES, Document

NAME = "KHR_draco_mesh_compression"
# What the encoder keeps (Draco's quantisation, glTF-Transform's defaults): positions to 14 bits of the
# bounding box, normals 10, texture coordinates 12; colours, joints and weights go in as they are.
POSITION_BITS, NORMAL_BITS, TEXCOORD_BITS = 14, 10, 12


def decode(doc: Document) -> None:
    """Every Draco primitive's accessors filled from its decoded bitstream; the extension dropped."""
    DracoPy = codec("DracoPy", f"{doc.path}: reading Draco-compressed meshes", LoadError)

    gltf = doc.gltf
    blobs: list[bytes] = []
    filled: dict[int, int] = {}  # accessor -> its new bufferView
    compressed: set[int] = set()
    for m, mesh in enumerate(gltf.meshes):
        for p, prim in enumerate(mesh.primitives):
            ext = (prim.extensions or {}).get(NAME)
            if ext is None:
                continue
            where = f"{doc.path}: mesh {m}" + (f" {mesh.name!r}" if mesh.name else "") + f" primitive {p} (Draco)"
            view = ext.get("bufferView")
            if not isinstance(view, int) or not 0 <= view < len(gltf.bufferViews):
                raise LoadError(f"{where}: its bufferView {view!r} does not exist")
            compressed.add(view)
            decoded = _decoded(doc, view, where, DracoPy)
            for name, unique in (ext.get("attributes") or {}).items():
                index = getattr(prim.attributes, name, None)
                if not isinstance(index, int) or not 0 <= index < len(gltf.accessors):
                    raise LoadError(f"{where}: attribute {name} has no accessor")
                if index in filled:
                    continue
                attribute = decoded.get_attribute_by_unique_id(int(unique))
                if attribute is None:
                    raise LoadError(f"{where}: attribute {name} names Draco attribute {unique}, which the data lacks")
                values = np.asarray(attribute["data"])
                acc = gltf.accessors[index]
                values = values.reshape(len(values), -1)
                if values.shape != (acc.count, TYPE_SIZES[acc.type]):
                    raise LoadError(f"{where}: attribute {name} decodes to {values.shape[0]} x {values.shape[1]} "
                                    f"values but its accessor declares {acc.count} x {TYPE_SIZES[acc.type]}")
                filled[index] = _place(gltf, blobs, as_component(values, acc), ARRAY_BUFFER)
                if acc.min and acc.max:  # the bounds of the decoded (quantised) values, as a validator reads them
                    stored = as_component(values, acc)
                    acc.min, acc.max = stored.min(axis=0).tolist(), stored.max(axis=0).tolist()
            if prim.indices is not None and prim.indices not in filled:
                acc = gltf.accessors[prim.indices]
                faces = np.asarray(decoded.faces).ravel()
                if len(faces) != acc.count:
                    raise LoadError(f"{where}: decodes to {len(faces)} indices but its accessor declares {acc.count}")
                if faces.size and faces.max() >= len(decoded.points):
                    raise LoadError(f"{where}: decoded indices reach past its {len(decoded.points)} vertices")
                filled[prim.indices] = _place(gltf, blobs, as_component(faces, acc), ELEMENT_ARRAY_BUFFER)
            prim.extensions = {k: v for k, v in prim.extensions.items() if k != NAME}
    base = len(gltf.bufferViews) - len(blobs)
    for index, view in filled.items():
        gltf.accessors[index].bufferView, gltf.accessors[index].byteOffset = view, None
    drop_extension(doc, NAME)
    repack(doc, {base + k: blob for k, blob in enumerate(blobs)}, compressed)
    doc.compression = doc.compression + ("draco",)


def _decoded(doc: Document, view: int, where: str, DracoPy):
    v = doc.gltf.bufferViews[view]
    data = doc.buffers[v.buffer][(v.byteOffset or 0): (v.byteOffset or 0) + v.byteLength]
    try:
        decoded = DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises ValueError / its own types on bad data
        raise LoadError(f"{where}: its Draco data can't be decoded ({type(exc).__name__}: {exc}): a truncated or "
                        f"damaged file") from None
    if not hasattr(decoded, "faces"):
        raise LoadError(f"{where}: its Draco data is a point cloud, not a mesh")
    return decoded


def _place(gltf, blobs: list[bytes], values: np.ndarray, target: int) -> int:
    """A new bufferView for ``values`` (its bytes kept in ``blobs`` until the document is repacked)."""
    blobs.append(values.tobytes())
    gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=len(blobs[-1]), target=target))
    return len(gltf.bufferViews) - 1


def encode(doc: Document) -> None:
    """Every indexed triangle primitive Draco-compressed (glTF-Transform's defaults), its vertex order kept, so
    its morph targets stay plain accessors beside the bitstream (as the extension has them); others are left
    plain.  Raises ``OutputError`` where Draco refuses."""
    DracoPy = codec("DracoPy", "--compress draco", OutputError)

    gltf = doc.gltf
    done: dict[tuple, dict] = {}
    replaced: dict[int, bytes] = {}
    used = False
    # accessors of primitives Draco can't hold keep their type (others may become float: ``_compressed``)
    frozen = {a for mesh in gltf.meshes for prim in mesh.primitives if prim.mode not in (None, 4) or
              prim.indices is None for a in vars(prim.attributes).values() if isinstance(a, int)}
    # signed integer attributes (KHR_mesh_quantization's), read before any of them is re-described as float
    floats = {a: doc.accessor(a).astype(np.float32) for mesh in gltf.meshes for prim in mesh.primitives
              for a in vars(prim.attributes).values() if isinstance(a, int) and a not in frozen and
              COMPONENT_DTYPES[gltf.accessors[a].componentType].kind == "i"}
    for m, mesh in enumerate(gltf.meshes):
        for prim in mesh.primitives:
            if prim.mode not in (None, 4) or prim.indices is None:
                continue
            names = {k: v for k, v in vars(prim.attributes).items() if isinstance(v, int)}
            key = (prim.indices, tuple(sorted(names.items())))
            if key not in done:
                done[key] = _compressed(doc, prim, names, replaced, DracoPy, m, frozen, floats)
            if done[key] is None:
                continue
            prim.extensions = {**(prim.extensions or {}), NAME: done[key]}
            used = True
    if not used:
        return
    # the plain accessors of compressed primitives lose their bufferViews (the bitstream holds them)
    plain = {a for mesh in gltf.meshes for prim in mesh.primitives if NAME not in (prim.extensions or {})
             for a in [*vars(prim.attributes).values(), prim.indices, *(v for t in prim.targets or []
                                                                      for v in dict(t).values())]
             if isinstance(a, int)}
    for mesh in gltf.meshes:
        for prim in mesh.primitives:
            if NAME in (prim.extensions or {}):
                for a in [*vars(prim.attributes).values(), prim.indices]:
                    if isinstance(a, int) and a not in plain:
                        gltf.accessors[a].bufferView, gltf.accessors[a].byteOffset = None, None
    referenced = {a.bufferView for a in gltf.accessors} | {i.bufferView for i in gltf.images} | \
        {s for a in gltf.accessors if a.sparse for s in (a.sparse.indices.bufferView, a.sparse.values.bufferView)} | \
        {e[NAME]["bufferView"] for mesh in gltf.meshes for p in mesh.primitives for e in [p.extensions or {}]
         if NAME in e}
    repack(doc, replaced, {i for i in range(len(gltf.bufferViews)) if i not in referenced})
    add_extension(doc, NAME)


def _compressed(doc: Document, prim, names: dict[str, int], replaced: dict[int, bytes], DracoPy, mesh: int,
                frozen: set[int], floats: dict[int, np.ndarray]):
    """The primitive's extension object (its bitstream a new bufferView), or None where Draco can't hold it.
    POSITION, NORMAL and TEXCOORD_0 are quantised (``*_BITS``); every other attribute (the baked AO among
    them) goes in as a lossless generic attribute, and the vertex order is kept, so the AO reads back as
    written.  Signed integer attributes (``KHR_mesh_quantization``'s positions and normals: DracoPy's generic
    attributes take float and unsigned only) become float accessors, unless ``frozen`` (shared with a
    primitive left plain); ``floats``: their values, as a reader of the quantised data sees them."""
    gltf = doc.gltf
    if any(i in frozen and COMPONENT_DTYPES[gltf.accessors[i].componentType].kind == "i" for i in names.values()):
        return None
    points = floats.get(names["POSITION"], doc.accessor(names["POSITION"])).astype(np.float32)
    faces = doc.accessor(prim.indices).reshape(-1, 3).astype(np.uint32)
    floats = {i: floats[i] for i in names.values() if i in floats}
    named = {"NORMAL": "normals", "TEXCOORD_0": "tex_coord"}
    given, generic, ids = {}, {}, {}
    for name, index in names.items():
        acc = gltf.accessors[index]
        if name == "POSITION":
            continue
        if name in named and not acc.normalized and acc.componentType == FLOAT:
            given[named[name]] = doc.accessor(index).astype(np.float64)
            continue
        if name in named and index in floats:
            given[named[name]] = floats[index].astype(np.float64)
            continue
        generic[len(generic) + 1] = floats.get(index, doc.accessor(index, raw=True))
        ids[name] = len(generic)
    try:
        blob = DracoPy.encode(points, faces, quantization_bits=POSITION_BITS, compression_level=7,
                              preserve_order=True, generic_attributes=generic or None,
                              normal_quantization_bits=NORMAL_BITS, tex_coord_quantization_bits=TEXCOORD_BITS,
                              **given)
        back = DracoPy.decode(blob)  # which unique id each named attribute got, and the counts kept
    except Exception as exc:
        raise OutputError(f"mesh {mesh}: Draco can't encode it ({type(exc).__name__}: {exc})") from None
    if len(back.points) != len(points) or len(np.asarray(back.faces)) != len(faces):
        return None
    kinds = {1: "NORMAL", 3: "TEXCOORD_0", 0: "POSITION"}
    for attribute in back.attributes:
        name = kinds.get(attribute["attribute_type"])
        if name and (name == "POSITION" or named.get(name) in given):
            ids[name] = attribute["unique_id"]
    for index, values in floats.items():
        _to_float(gltf.accessors[index], values)
    gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=len(blob)))
    replaced[len(gltf.bufferViews) - 1] = blob
    return {"bufferView": len(gltf.bufferViews) - 1, "attributes": ids}


def _to_float(acc, values: np.ndarray) -> None:
    """``acc`` re-described as float ``values`` (its bounds theirs): the Draco bitstream will hold them."""
    if acc.componentType == FLOAT:
        return
    acc.componentType, acc.normalized = FLOAT, None
    if acc.min and acc.max:
        acc.min, acc.max = values.min(axis=0).tolist(), values.max(axis=0).tolist()
