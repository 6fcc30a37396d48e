"""``--pack-into IMAGE --channel r|g|b|a``: AO into one channel of a copy of an engine's packed map.

Engines pack AO into images of their own: Unreal's ORM (R: the channel glTF's occlusionTexture reads),
Unity HDRP's mask map (G), URP's packed maps (G).  The copy keeps every other channel bit for bit (the image
is read and written in its own pixel type: 8- or 16-bit integers or floats) and writes AO in the chosen one,
quantised as that type is (8-bit: round(255 ao)).  It must be the size of the AO map and belong to the UVs
the map is baked on: the model's own (a generated layout matches no existing image, and is refused), one map
(a bake of several materials' maps is refused: which image is whose?).

With an image OUTPUT (maps only) the packed copy is the output file; with a glTF output it is written beside
it, ``<output stem>_<image name>``, with the other images.  The source image is never overwritten.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.core.errors import LoadError, OutputError
from aobake.core.settings import CHANNELS, BakeSettings
from aobake.io.image import encode_native, image_shape, read_native
from aobake.sampling.texels import AoImage
from aobake.sampling.uv import UvPlan


def packed_path(output: Path, settings: BakeSettings, maps_only: bool) -> Path:
    """Where the packed copy goes: ``output`` itself (maps only), else beside it."""
    source = Path(settings.pack_into)
    return Path(output) if maps_only else Path(output).with_name(f"{Path(output).stem}_{source.name}")


def check_pack(plan: UvPlan, settings: BakeSettings, output: Path, maps_only: bool) -> None:
    """Refuse (``OutputError``) a ``--pack-into`` this plan can't fill, before the bake runs."""
    source, target = Path(settings.pack_into), packed_path(output, settings, maps_only)
    if not source.is_file():
        raise LoadError(f"{source}: --pack-into: no such image file")
    if len(plan.groups) != 1:
        raise OutputError(f"{source}: --pack-into takes one image, and this bake makes {len(plan.groups)} AO maps "
                          f"({', '.join(g.name for g in plan.groups)}): bake one material at a time, or drop it")
    if plan.groups[0].texcoord is None:
        raise OutputError(f"{source}: --pack-into writes into an image of the model's own UVs, and this bake "
                          f"generated a new layout ({'; '.join(plan.groups[0].reasons)}): use --uv to pick the set "
                          f"the image belongs to")
    if maps_only and target.suffix.lower() != source.suffix.lower():
        raise OutputError(f"{target}: the packed copy of {source.name} keeps its format: name the output "
                          f"{target.stem}{source.suffix}")
    try:
        h, w, c = image_shape(source)
    except (OSError, ValueError) as error:
        raise LoadError(f"{source}: --pack-into can't read the image: {error}") from None
    group = plan.groups[0]
    if (h, w) != (group.height, group.width):
        raise OutputError(f"{source}: is {w}x{h}, and the AO map {group.width}x{group.height}: bake with "
                          f"--texture {w}" + ("" if w == h else " (aobake bakes square maps)"))
    if CHANNELS.index(settings.channel) >= c:
        raise OutputError(f"{source}: has {c} channel(s), so no {settings.channel}: pick --channel "
                          f"{'/'.join(CHANNELS[:c])}")


def packed_file(plan: UvPlan, images: tuple[AoImage, ...], output: Path, settings: BakeSettings,
                maps_only: bool) -> dict[Path, bytes]:
    """{path: bytes} of the copy of ``settings.pack_into`` with AO in ``settings.channel`` (``check_pack``
    refused, after the UV stage, what this could not fill)."""
    source, target, image = Path(settings.pack_into), packed_path(output, settings, maps_only), images[0]
    try:
        pixels = read_native(source)
    except (OSError, ValueError) as error:
        raise LoadError(f"{source}: --pack-into can't read the image: {error}") from None
    if pixels.shape[:2] != image.values.shape:  # (the header said otherwise: a truncated or odd file)
        raise OutputError(f"{source}: its pixels are {pixels.shape[1]}x{pixels.shape[0]}, not the AO map's size")
    k = CHANNELS.index(settings.channel)
    out = pixels.copy()
    out[:, :, k] = quantised(image.values, pixels.dtype)
    return {target: encode_native(out, source.suffix)}


def quantised(values: np.ndarray, dtype) -> np.ndarray:
    """AO in [0, 1] as ``dtype`` stores it: integers rounded to their full range, floats as they are."""
    v = np.clip(np.asarray(values, np.float64), 0.0, 1.0)
    if np.issubdtype(dtype, np.integer):
        return np.rint(v * np.iinfo(dtype).max).astype(dtype)
    return v.astype(dtype)
