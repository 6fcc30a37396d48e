"""glTF 2.0 documents: open (.gltf, .glb, data URIs), decode accessors, append data, save.

The document is edited in place with pygltflib, never re-exported through a
lossy path: everything the bake does not touch (nodes, materials, animations,
skins, extras, extensions, existing buffers) is written back as it was read.
New data is collected in ``Document.new_data`` (bufferViews on buffer -1) and
placed by the writer as one new buffer, so existing bufferViews keep their offsets.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pygltflib

from aobake.core import registry
from aobake.core.errors import LoadError

COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
FLOAT, UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT = 5126, 5121, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963

# Extensions that compress geometry are decoded on reading by their codec (``core.registry.CODECS``,
# ``io.compression``); a meshopt fallback buffer holds no bytes of its own.
MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")


@dataclass
class Document:
    """A glTF document with its binary buffers resolved.

    gltf:      the pygltflib object (edited in place by the writer).
    buffers:   bytes of every buffer, by index.
    path:      the file it came from; external URIs resolve against its folder.
    new_data:  bytes appended by the writer, stored as one new buffer on save.
    compression: the geometry compression the file had, decoded on reading ("draco", "meshopt").
    """

    gltf: pygltflib.GLTF2
    buffers: list[bytes]
    path: Path
    new_data: bytearray = field(default_factory=bytearray)
    compression: tuple[str, ...] = ()

    # -- reading -----------------------------------------------------------
    def accessor(self, index: int, raw: bool = False) -> np.ndarray:
        """Decode accessor ``index`` into a (count, n) array (float64 if normalized, unless ``raw``)."""
        return read_accessor(self, index, raw)

    def gather_accessor(self, index: int, rows: np.ndarray, minmax: bool = False) -> int:
        """A new accessor holding rows ``rows`` of accessor ``index``, same type and normalization."""
        old = self.gltf.accessors[index]
        data = self.accessor(index, raw=True)[rows]
        target = ARRAY_BUFFER if old.type in ("SCALAR", "VEC2", "VEC3", "VEC4") else None
        new = self.add_accessor(data, target=target, normalized=bool(old.normalized),
                                minmax=minmax or bool(old.min))
        self.gltf.accessors[new].name = old.name
        return new

    # -- writing -----------------------------------------------------------
    def add_accessor(self, data: np.ndarray, *, target: int | None = ARRAY_BUFFER,
                     normalized: bool = False, minmax: bool = False) -> int:
        """Append ``data`` (count, n) as a new bufferView + accessor; returns its index."""
        data = np.ascontiguousarray(data)
        if data.ndim == 1:
            data = data[:, None]
        component = {np.dtype(v).name: k for k, v in COMPONENT_DTYPES.items()}[data.dtype.name]
        kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[data.shape[1]]
        little = data.astype(data.dtype.newbyteorder("<"), copy=False)
        element = little.dtype.itemsize * data.shape[1]
        stride = None
        if target == ARRAY_BUFFER and element % 4:  # vertex attributes: elements 4-byte aligned
            stride = element + (-element) % 4
            padded = np.zeros((len(data), stride), np.uint8)
            padded[:, :element] = little.view(np.uint8).reshape(len(data), element)
            blob = padded.tobytes()
        else:
            blob = little.tobytes()
        view = self.add_buffer_view(blob, target=target)
        if stride:
            self.gltf.bufferViews[view].byteStride = stride
        acc = pygltflib.Accessor(bufferView=view, componentType=component, count=int(data.shape[0]),
                                 type=kind, normalized=bool(normalized))  # (false written: as it reads back)
        if minmax and len(data):
            finite = np.where(np.isfinite(data), data, 0) if data.dtype.kind == "f" else data
            acc.min = [v.item() for v in finite.min(axis=0)]
            acc.max = [v.item() for v in finite.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def put_accessor(self, data: np.ndarray, replacing: int | None, **options) -> int:
        """``add_accessor``'s, written over accessor ``replacing`` where it holds data of the same shape and
        type in a bufferView of its own (what an earlier aobake bake wrote and this one replaces: the file
        keeps its layout, so the same bake of its own output writes the same bytes); else a new one."""
        if replacing is not None:
            scratch = Document(gltf=pygltflib.GLTF2(), buffers=[], path=self.path)
            probe = scratch.gltf.accessors[scratch.add_accessor(data, **options)]
            view = scratch.gltf.bufferViews[probe.bufferView]
            old = self.gltf.accessors[replacing]
            same = (old.componentType, old.type, old.count, bool(old.normalized), old.sparse, old.byteOffset or 0) == \
                (probe.componentType, probe.type, probe.count, bool(probe.normalized), None, 0)
            shared = sum(a.bufferView == old.bufferView for a in self.gltf.accessors) > 1
            if same and not shared and old.bufferView is not None and \
                    self.gltf.bufferViews[old.bufferView].byteStride == view.byteStride and \
                    self.rewrite_view(old.bufferView, bytes(scratch.new_data[view.byteOffset:])):
                old.min, old.max, old.normalized = probe.min, probe.max, probe.normalized
                return replacing
        return self.add_accessor(data, **options)

    def rewrite_view(self, view: int, blob: bytes) -> bool:
        """Put ``blob`` into bufferView ``view`` in place, where it is as long as the view and the view lies
        in the file's own binary chunk (a buffer with no URI: an external .bin or a data URI is copied to the
        output as it is, so what is written into it here would be lost); whether it did (``put_accessor``)."""
        v = self.gltf.bufferViews[view]
        if v.byteLength != len(blob) or v.buffer is None or not 0 <= v.buffer < len(self.buffers) or \
                v.buffer >= len(self.gltf.buffers) or self.gltf.buffers[v.buffer].uri is not None:
            return False
        data = bytearray(self.buffers[v.buffer])
        start = v.byteOffset or 0
        if start + len(blob) > len(data):
            return False
        data[start:start + len(blob)] = blob
        self.buffers[v.buffer] = bytes(data)
        return True

    def add_buffer_view(self, blob: bytes, *, target: int | None = None) -> int:
        """Append ``blob`` to the new buffer (4-byte aligned) and return a bufferView index."""
        pad = (-len(self.new_data)) % 4
        self.new_data.extend(b"\0" * pad)
        view = pygltflib.BufferView(buffer=-1, byteOffset=len(self.new_data), byteLength=len(blob), target=target)
        self.new_data.extend(blob)
        self.gltf.bufferViews.append(view)
        return len(self.gltf.bufferViews) - 1


def open_document(path: Path) -> Document:
    """Read a .gltf or .glb file and resolve all of its buffers."""
    path = Path(path)
    raw = _read_bytes(path)
    is_glb = raw[:4] == b"glTF"
    try:
        if is_glb:
            gltf = pygltflib.GLTF2.load_from_bytes(raw)
        else:
            text = raw.decode("utf-8-sig")
            gltf = pygltflib.GLTF2.from_json(text)
    except Exception as exc:  # pygltflib raises many kinds on bad input
        kind = "GLB" if is_glb else "glTF JSON"
        raise LoadError(f"{path}: not a valid {kind} file ({type(exc).__name__}: {exc})") from None
    if not isinstance(gltf, pygltflib.GLTF2):
        raise LoadError(f"{path}: not a valid {'GLB' if is_glb else 'glTF JSON'} file (no glTF document in it)")
    if gltf.asset is None or not str(getattr(gltf.asset, "version", "")).startswith("2"):
        raise LoadError(f"{path}: not a glTF 2.0 asset (asset.version is missing or not 2.x)")
    buffers: list[bytes] = []
    for i, buf in enumerate(gltf.buffers):
        uri = buf.uri
        fallback = uri is None and is_fallback(buf)
        if fallback:
            data = b""  # stands in for meshopt-compressed views: decoded below
        elif uri is None:
            blob = gltf.binary_blob() if is_glb and i == 0 else None
            if blob is None:
                raise LoadError(f"{path}: buffer {i} has no uri and no GLB binary chunk")
            data = bytes(blob)
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1], validate=False)
            except Exception:
                raise LoadError(f"{path}: buffer {i} has a malformed data URI") from None
        else:
            ext_path = path.parent / unquote(uri)
            try:
                data = ext_path.read_bytes()
            except OSError as exc:
                raise LoadError(f"{path}: buffer {i} file {uri!r} can't be read ({exc.strerror or exc})") from None
        if buf.byteLength is not None and len(data) < buf.byteLength and not fallback:
            raise LoadError(f"{path}: buffer {i} holds {len(data)} bytes but declares byteLength {buf.byteLength} "
                            f"(truncated file?)")
        buffers.append(data)
    for i, view in enumerate(gltf.bufferViews):
        if not isinstance(view.buffer, int) or not 0 <= view.buffer < len(buffers):
            raise LoadError(f"{path}: bufferView {i} points at missing buffer {view.buffer!r}")
        if any(name in (view.extensions or {}) for name in MESHOPT):
            continue  # its compressed bytes are checked by the decoder
        length, offset = view.byteLength, view.byteOffset or 0
        if not isinstance(length, int) or not isinstance(offset, int) or length < 0 or offset < 0 or \
                offset + length > len(buffers[view.buffer]):
            raise LoadError(f"{path}: bufferView {i} (offset {offset!r}, length {length!r}) lies outside buffer "
                            f"{view.buffer} ({len(buffers[view.buffer])} bytes)")
    doc = Document(gltf=gltf, buffers=buffers, path=path)
    codecs = {registry.CODECS[ext]: ext for ext in gltf.extensionsUsed or [] if ext in registry.CODECS}
    for module in sorted(codecs, reverse=True):  # meshopt's buffers first: Draco's bitstream may sit in one
        registry.load(registry.CODECS, codecs[module]).decode(doc)
    return doc


def is_fallback(buffer: pygltflib.Buffer) -> bool:
    """A meshopt fallback buffer: it stands in for compressed views' plain bytes and holds none of its own."""
    return any((buffer.extensions or {}).get(name, {}).get("fallback") for name in MESHOPT)


def read_accessor(doc: Document, index: int, raw: bool = False) -> np.ndarray:
    gltf = doc.gltf
    where = f"{doc.path}: accessor {index}"
    if index is None or not 0 <= index < len(gltf.accessors):
        raise LoadError(f"{doc.path}: accessor {index} does not exist")
    acc = gltf.accessors[index]
    dtype = COMPONENT_DTYPES.get(acc.componentType)
    n = TYPE_SIZES.get(acc.type)
    if dtype is None or n is None:
        raise LoadError(f"{where} has an invalid componentType/type ({acc.componentType}, {acc.type})")
    count = int(acc.count or 0)
    if count < 0 or count > 1 << 31:
        raise LoadError(f"{where} has an absurd count {count}")
    if acc.bufferView is None:
        out = np.zeros((count, n), dtype)
    else:
        if not 0 <= acc.bufferView < len(gltf.bufferViews):
            raise LoadError(f"{where} points at missing bufferView {acc.bufferView}")
        view = gltf.bufferViews[acc.bufferView]
        if view.buffer == -1:  # data this session added, not yet placed in a buffer
            buf = bytes(doc.new_data)
        elif not 0 <= view.buffer < len(doc.buffers):
            raise LoadError(f"{where}: bufferView {acc.bufferView} points at missing buffer {view.buffer}")
        else:
            buf = doc.buffers[view.buffer]
        for name in ("byteLength", "byteOffset", "byteStride"):
            value = getattr(view, name)
            if (value is None and name == "byteLength") or (value is not None and (
                    not isinstance(value, int) or isinstance(value, bool) or value < 0)):
                raise LoadError(f"{where}: bufferView {acc.bufferView} has an invalid {name} ({value!r})")
        if acc.byteOffset is not None and (not isinstance(acc.byteOffset, int) or acc.byteOffset < 0):
            raise LoadError(f"{where} has an invalid byteOffset ({acc.byteOffset!r})")
        elem = dtype.itemsize * n
        stride = view.byteStride or elem
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        end = start + (stride * (count - 1) + elem if count else 0)
        view_end = (view.byteOffset or 0) + view.byteLength
        if end > view_end or view_end > len(buf):
            raise LoadError(f"{where} reads bytes {start}..{end} outside its bufferView/buffer "
                            f"(view ends at {view_end}, buffer has {len(buf)} bytes)")
        out = np.ndarray((count, n), dtype, buffer=buf, offset=start, strides=(stride, dtype.itemsize)).copy()
    if acc.sparse is not None and acc.sparse.count:
        sp = acc.sparse
        idx = _raw_view(doc, sp.indices.bufferView, sp.indices.byteOffset or 0,
                        COMPONENT_DTYPES[sp.indices.componentType], 1, sp.count, where).ravel()
        vals = _raw_view(doc, sp.values.bufferView, sp.values.byteOffset or 0, dtype, n, sp.count, where)
        if idx.size and idx.max() >= count:
            raise LoadError(f"{where}: sparse index {int(idx.max())} outside count {count}")
        out[idx.astype(np.int64)] = vals
    if acc.normalized and dtype.kind in "iu" and not raw:
        bits = dtype.itemsize * 8
        scale = float((1 << (bits - 1)) - 1 if dtype.kind == "i" else (1 << bits) - 1)
        return np.maximum(out.astype(np.float64) / scale, -1.0)
    return out


def _raw_view(doc, view_index, offset, dtype, n, count, where) -> np.ndarray:
    view = doc.gltf.bufferViews[view_index]
    buf = doc.buffers[view.buffer]
    start = (view.byteOffset or 0) + offset
    end = start + dtype.itemsize * n * count
    if end > len(buf):
        raise LoadError(f"{where}: sparse data outside its buffer")
    return np.frombuffer(buf, dtype, count * n, start).reshape(count, n)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise LoadError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise LoadError(f"{path}: is a folder, not a file") from None
    except OSError as exc:
        raise LoadError(f"{path}: can't be read ({exc.strerror or exc})") from None


def node_local_matrix(node: pygltflib.Node) -> np.ndarray:
    """A node's local 4x4 transform (column vectors), from matrix or TRS."""
    if node.matrix is not None and len(node.matrix) == 16:
        return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T
    t = np.asarray(node.translation or (0, 0, 0), np.float64)
    x, y, z, w = (node.rotation or (0, 0, 0, 1))
    q = np.array([x, y, z, w], np.float64)
    norm = np.linalg.norm(q)
    x, y, z, w = q / norm if norm > 0 else (0, 0, 0, 1)
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    s = np.asarray(node.scale or (1, 1, 1), np.float64)
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m
