"""Compressed glTF: what the codecs share.  An extension's codec (``io.draco``, ``io.meshopt``) is named in
``core.registry.CODECS`` by the extension it reads, and imported only when a file uses it (glTF-Transform's
``registerExtensions`` / ``registerDependencies``): the document's reader never imports a codec.

A codec module offers ``decode(doc)`` (the document edited in place into plain glTF: accessors on plain
bufferViews, the extension dropped) and ``encode(doc)`` (the reverse, for the writer); each raises
``LoadError`` / ``OutputError`` naming the mesh or bufferView whose data is broken.  Decoding leaves one
buffer holding every bufferView's bytes (``repack``): compressed bytes nothing reads any more are dropped.
"""

from __future__ import annotations

import importlib

import numpy as np
import pygltflib

from aobake.core.errors import AobakeError
from aobake.io.gltf import COMPONENT_DTYPES, Document


def codec(module: str, what: str, error: type[AobakeError]):
    """The codec library ``module`` imported, or ``error`` saying how to install it (extra ``compressed``)."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise error(f"{what} needs the {module} package: pip install 'aobake[compressed]'") from None


def repack(doc: Document, replaced: dict[int, bytes], dropped: set[int] = frozenset()) -> None:
    """Every bufferView's bytes (``replaced[i]`` where given, else its own) into one new buffer 0, 8-byte
    aligned, in view order; views in ``dropped`` removed and the view indices of accessors, images and Draco
    primitives renumbered (an extension of another kind that names a bufferView would need adding here)."""
    gltf = doc.gltf
    blob = bytearray()
    keep = [i for i in range(len(gltf.bufferViews)) if i not in dropped]
    renumber = {old: new for new, old in enumerate(keep)}
    views = []
    for i in keep:
        view = gltf.bufferViews[i]
        if i in replaced:
            data = replaced[i]
        else:
            offset = view.byteOffset or 0
            data = doc.buffers[view.buffer][offset: offset + view.byteLength]
        blob.extend(b"\0" * ((-len(blob)) % 8))
        view.buffer, view.byteOffset, view.byteLength = 0, len(blob), len(data)
        blob.extend(data)
        views.append(view)
    gltf.bufferViews = views
    for acc in gltf.accessors:
        if acc.bufferView is not None:
            acc.bufferView = renumber[acc.bufferView]
        if acc.sparse is not None:
            acc.sparse.indices.bufferView = renumber[acc.sparse.indices.bufferView]
            acc.sparse.values.bufferView = renumber[acc.sparse.values.bufferView]
    for image in gltf.images:
        if image.bufferView is not None:
            image.bufferView = renumber[image.bufferView]
    for mesh in gltf.meshes:  # a Draco primitive's bitstream
        for prim in mesh.primitives:
            draco = (prim.extensions or {}).get("KHR_draco_mesh_compression")
            if draco is not None and draco.get("bufferView") in renumber:
                draco["bufferView"] = renumber[draco["bufferView"]]
    extras = gltf.buffers[0].extras if gltf.buffers else None
    gltf.buffers = [pygltflib.Buffer(byteLength=len(blob), extras=extras)] if blob else []
    doc.buffers = [bytes(blob)] if blob else []


def drop_extension(doc: Document, name: str) -> None:
    """``name`` out of extensionsUsed and extensionsRequired."""
    gltf = doc.gltf
    gltf.extensionsUsed = [e for e in gltf.extensionsUsed or [] if e != name]
    gltf.extensionsRequired = [e for e in gltf.extensionsRequired or [] if e != name]


def add_extension(doc: Document, name: str, required: bool = True) -> None:
    gltf = doc.gltf
    if name not in (gltf.extensionsUsed or []):
        gltf.extensionsUsed = [*(gltf.extensionsUsed or []), name]
    if required and name not in (gltf.extensionsRequired or []):
        gltf.extensionsRequired = [*(gltf.extensionsRequired or []), name]


def as_component(values: np.ndarray, acc: pygltflib.Accessor) -> np.ndarray:
    """Decoded ``values`` in the accessor's component type (normalized integers from floats scaled back)."""
    dtype = COMPONENT_DTYPES[acc.componentType]
    values = np.asarray(values)
    if dtype.kind in "iu" and values.dtype.kind == "f" and acc.normalized:
        info = np.iinfo(dtype)
        values = np.rint(np.clip(values, -1 if dtype.kind == "i" else 0, 1) * info.max)
    elif dtype.kind in "iu" and values.dtype.kind == "f":  # (integers through Draco's float quantisation)
        values = np.rint(values)
    return np.ascontiguousarray(values.astype(dtype.newbyteorder("<"), copy=False))
