"""Images through OpenImageIO: encode arrays as PNG or EXR bytes, decode glTF images.

Values are linear: glTF's occlusionTexture (and metallicRoughness) data is
not sRGB-encoded, so AO values are stored as they are, in [0, 1], quantised
by rounding (8- or 16-bit PNG) or as 32-bit floats (EXR).  OpenImageIO's
Python binding writes and reads files, so bytes pass through a temporary file.
"""

from __future__ import annotations

import base64
import os
import tempfile
from contextlib import contextmanager
from urllib.parse import unquote

import numpy as np


def encode_png(values: np.ndarray, bits: int = 8) -> bytes:
    """PNG bytes of a (H, W) or (H, W, C) array in [0, 1], 8- or 16-bit, linear values."""
    import OpenImageIO as oiio

    dtype, fmt = (np.uint8, oiio.UINT8) if bits == 8 else (np.uint16, oiio.UINT16)
    arr = np.array(values, np.float64)  # one copy, then in place: round(clip(v, 0, 1) * max)
    np.clip(arr, 0, 1, out=arr)
    arr *= np.iinfo(dtype).max
    return _encode(np.rint(arr, out=arr).astype(dtype), fmt, ".png")


def encode_exr(values: np.ndarray) -> bytes:
    """EXR bytes (32-bit float, zip compressed) of a (H, W) or (H, W, C) array, linear values."""
    import OpenImageIO as oiio

    return _encode(np.asarray(values, np.float32), oiio.FLOAT, ".exr")


def decode(blob: bytes, suffix: str = ".png") -> np.ndarray:
    """(H, W, C) float64 in [0, 1] (integer formats) or as stored (float formats) from image bytes."""
    import OpenImageIO as oiio

    with _temporary(suffix) as path:
        with open(path, "wb") as fh:
            fh.write(blob)
        image = oiio.ImageInput.open(path)
        if image is None:
            raise ValueError(f"OpenImageIO can't read the image: {oiio.geterror()}")
        try:
            pixels = image.read_image(oiio.FLOAT)
        finally:
            image.close()
    pixels = np.asarray(pixels, np.float64)
    return pixels if pixels.ndim == 3 else pixels[:, :, None]


NATIVE = {"uint8": "UINT8", "uint16": "UINT16", "float32": "FLOAT", "float16": "HALF"}


def read_native(path) -> np.ndarray:
    """(H, W, C) pixels of an image file as stored (uint8, uint16, float16 or float32): nothing converted,
    so what is written back from them keeps every value bit for bit.  ``ValueError`` if unreadable."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # the colour channels as stored, not multiplied by alpha
    image = oiio.ImageInput.open(str(path), config)
    if image is None:
        raise ValueError(oiio.geterror() or "not an image OpenImageIO can read")
    try:
        stored = str(image.spec().format)
        pixels = image.read_image(stored if stored in ("uint8", "uint16", "half") else "float")
    finally:
        image.close()
    if pixels is None:
        raise ValueError(oiio.geterror() or "its pixels can't be read")
    pixels = np.asarray(pixels)
    return pixels if pixels.ndim == 3 else pixels[:, :, None]


def decode_native(blob: bytes, suffix: str = ".png") -> np.ndarray:
    """``read_native`` of image bytes."""
    with _temporary(suffix) as path:
        with open(path, "wb") as fh:
            fh.write(blob)
        return read_native(path)


def image_shape(path) -> tuple[int, int, int]:
    """(height, width, channels) of an image file, from its header.  ``ValueError`` if unreadable."""
    import OpenImageIO as oiio

    image = oiio.ImageInput.open(str(path))
    if image is None:
        raise ValueError(oiio.geterror() or "not an image OpenImageIO can read")
    spec = image.spec()
    image.close()
    return spec.height, spec.width, spec.nchannels


def encode_native(pixels: np.ndarray, suffix: str) -> bytes:
    """``pixels`` (H, W, C) of a ``read_native`` type as image bytes of ``suffix`` (.png, .exr, .tif ...)."""
    import OpenImageIO as oiio

    return _encode(pixels, getattr(oiio, NATIVE[pixels.dtype.name]), suffix.lower(), unassociated=True)


def read_texture_image(doc, texture: int) -> np.ndarray | None:
    """The pixels of glTF texture ``texture``'s image, (H, W, C) float64, or None if it can't be read."""
    blob, mime = image_bytes(doc, texture)
    if blob is None:
        return None
    try:
        return decode(blob, ".jpg" if mime == "image/jpeg" else ".png")
    except ValueError:
        return None


def image_bytes(doc, texture: int):
    """(bytes or None, mimeType) of glTF texture ``texture``'s source image (bufferView, data URI or file)."""
    gltf = doc.gltf
    if texture is None or not 0 <= texture < len(gltf.textures):
        return None, None
    source = gltf.textures[texture].source
    if source is None or not 0 <= source < len(gltf.images):
        return None, None
    image = gltf.images[source]
    mime = image.mimeType
    if image.bufferView is not None:
        view = gltf.bufferViews[image.bufferView]
        start = view.byteOffset or 0
        return doc.buffers[view.buffer][start:start + view.byteLength], mime
    uri = image.uri or ""
    if uri.startswith("data:"):
        mime = mime or uri[5:].split(";", 1)[0]
        return base64.b64decode(uri.split(",", 1)[1]), mime
    try:
        path = doc.path.parent / unquote(uri)
        return path.read_bytes(), mime or ("image/jpeg" if path.suffix.lower() in (".jpg", ".jpeg") else "image/png")
    except OSError:
        return None, mime


def _encode(data: np.ndarray, fmt, suffix: str, unassociated: bool = False) -> bytes:
    import OpenImageIO as oiio

    if data.ndim == 2:
        data = data[:, :, None]
    h, w, c = data.shape
    with _temporary(suffix) as path:
        out = oiio.ImageOutput.create(path)
        if out is None:
            raise RuntimeError(f"OpenImageIO can't write {suffix}: {oiio.geterror()}")
        spec = oiio.ImageSpec(w, h, c, fmt)
        spec.attribute("oiio:ColorSpace", "linear")
        if unassociated:  # the values are as stored: OpenImageIO must not divide them by alpha
            spec.attribute("oiio:UnassociatedAlpha", 1)
        if suffix == ".png":
            # Paeth alone: half the time of libpng's adaptive filter choice, and as small (2048^2 AO: 0.13 ->
            # 0.07 s, 257 -> 255 kB), at zlib's default level for one channel; several channels (an artist's
            # ORM copy: noise-like roughness and metalness) at level 4: the water bottle's 2048^2 ORM 0.74 ->
            # 0.25 s, 2.44 -> 2.70 MB (an AO map alone at 4: 0.09 -> 0.06 s, 7% larger: not worth it)
            spec.attribute("png:compressionLevel", 6 if c == 1 else 4)
            spec.attribute("png:filter", 128)
        if suffix == ".exr":
            spec.attribute("compression", "zip")
            spec.attribute("DateTime", "")  # (OpenEXR's writer stamps the time otherwise: not reproducible)
            if c == 1:
                spec.channelnames = ("Y",)
        out.open(path, spec)
        out.write_image(data)
        out.close()
        with open(path, "rb") as fh:
            return fh.read()


@contextmanager
def _temporary(suffix: str):
    fd, path = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    try:
        yield path
    finally:
        os.unlink(path)


def bilinear(values: np.ndarray, uv: np.ndarray, repeat: bool = True) -> np.ndarray:
    """``values`` (H, W) read at glTF UVs ``uv`` (N, 2) as a LINEAR sampler does (texel centres at
    (i + 0.5) / W), repeating (glTF's default wrap) or clamped to the edge."""
    texel, weight = bilinear_taps(uv, values.shape[1], values.shape[0], repeat)
    return (np.asarray(values, np.float64).reshape(-1)[texel] * weight).sum(axis=1)


def bilinear_taps(uv: np.ndarray, width: int, height: int, repeat: bool = True):
    """(flat texel indices (N, 4), weights (N, 4)) of a LINEAR sampler's read at glTF UVs ``uv`` (N, 2) of a
    ``width`` x ``height`` image, repeating or clamped (``bilinear``; the seams' stitch solves over them)."""
    x, y = uv[:, 0] * width - 0.5, uv[:, 1] * height - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    xs = np.stack([x0, x0 + 1, x0, x0 + 1], axis=1).astype(np.int64)
    ys = np.stack([y0, y0, y0 + 1, y0 + 1], axis=1).astype(np.int64)
    if repeat:
        xs, ys = xs % width, ys % height
    else:
        xs, ys = np.clip(xs, 0, width - 1), np.clip(ys, 0, height - 1)
    weight = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return ys * width + xs, weight
