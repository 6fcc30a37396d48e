"""Images through OpenImageIO: encode arrays as PNG bytes.

Values are linear (glTF's occlusionTexture is not sRGB-encoded), in [0, 1],
quantised by rounding.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np


def encode_png(values: np.ndarray, bits: int = 8) -> bytes:
    """PNG bytes of a (H, W) or (H, W, C) array in [0, 1], 8- or 16-bit, linear values."""
    import OpenImageIO as oiio

    arr = np.clip(np.asarray(values, np.float64), 0, 1)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    dtype, fmt = (np.uint8, oiio.UINT8) if bits == 8 else (np.uint16, oiio.UINT16)
    data = np.round(arr * np.iinfo(dtype).max).astype(dtype)
    h, w, c = data.shape
    fd, path = tempfile.mkstemp(suffix=".png")
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(path)
        if out is None:
            raise RuntimeError(f"OpenImageIO can't write PNG: {oiio.geterror()}")
        spec = oiio.ImageSpec(w, h, c, fmt)
        spec.attribute("oiio:ColorSpace", "linear")
        out.open(path, spec)
        out.write_image(data)
        out.close()
        with open(path, "rb") as fh:
            return fh.read()
    finally:
        os.unlink(path)
