"""``--existing-occlusion multiply`` (the default): an artist's occlusion map times the baked AO.

Real assets often carry AO already, baked from their high-poly source (the FlightHelmet's ORM images hold
it in R); replacing it would lose that detail.  With ``multiply`` the written map is the artist's
occlusion, as glTF defines it (1 + strength (R - 1)), times the baked AO, texel by texel:

- on the baked map's layout: at every texel centre inside a triangle, the artist's UVs are interpolated
  and their map read bilinearly (repeating, as glTF's default sampler does; on the artist's own UV set at
  the map's size the read is the texel itself, so it is taken as it is: 1.2 s less on the water bottle's
  2048^2 map, the same bytes); texels outside every
  triangle (the chart rims and the padding) take the value of their nearest such texel, so the padding
  stays as clean as the bake's;
- where the bake uses the artist map's own UV set at its size, the texels are the same, and the product
  goes into R of a copy of the artist's image (an ORM keeps G and B, and A, bit for bit); the material's
  occlusionTexture names the copy, with strength 1 (the strength is in the product).

Every multiply says so in a warning (stderr), naming the material.  An artist's map is the material's
occlusionTexture unless aobake wrote it (``io.marks``): aobake's own AO from an earlier bake is replaced,
and where that bake multiplied into an artist's map, the artist's original (kept in the file) is
multiplied again, so re-baking never compounds.

``replace`` writes the baked AO instead (reported), ``keep`` leaves such materials unbaked and ``error``
refuses them; both are decided when the layout is planned (``sampling.uv.plan_uvs``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core.settings import BakeSettings
from aobake.io.image import bilinear, decode_native, encode_native, image_bytes
from aobake.io.scene import Scene
from aobake.output.pack import quantised
from aobake.sampling.layout import source_key
from aobake.sampling.raster import rasterize
from aobake.sampling.texels import AoImage, nearest_covered
from aobake.sampling.uv import UvPlan, existing_occlusion


@dataclass(frozen=True)
class Multiplied:
    """One AO image with the artist's maps multiplied in.

    values:    (H, W) float32 the product.
    materials: the glTF materials whose own maps were multiplied in.
    orm:       the artist's image bytes with the product in R (same UV set and size), or None.
    notes:     what was done, in words.
    warnings:  one line per material multiplied, for stderr: which, and how to replace instead.
    """

    values: np.ndarray
    materials: tuple[int, ...]
    orm: bytes | None
    notes: tuple[str, ...]
    warnings: tuple[str, ...] = ()


def multiplied(scene: Scene, plan: UvPlan, images: tuple[AoImage, ...], settings: BakeSettings) -> list:
    """Per AO image, its ``Multiplied`` product, or None where no material of it has a map to keep."""
    if settings.existing_occlusion != "multiply" or scene.document is None:
        return [None] * len(images)
    return [_multiply(scene, plan, g, image) for g, image in enumerate(images)]


def with_artist_maps(images: tuple[AoImage, ...], products: list) -> tuple[AoImage, ...]:
    """``images`` with each ``Multiplied`` product's values in place of the baked ones."""
    return tuple(image if product is None else AoImage(product.values, image.covered, image.tiles)
                 for image, product in zip(images, products))


def _multiply(scene: Scene, plan: UvPlan, g: int, image: AoImage) -> Multiplied | None:
    group = plan.groups[g]
    height, width = image.values.shape
    factor = np.full((height, width), np.nan)
    materials, notes, read, done = [], [], {}, set()
    for i in group.parts:
        part = scene.parts[i]
        info = existing_occlusion(scene, part.material)
        key = source_key(part)
        if info is None or key in done:
            continue
        done.add(key)
        label = f"material {part.material} {scene.document.gltf.materials[part.material].name or ''}".strip()
        if info.extensions and "KHR_texture_transform" in info.extensions:
            notes.append(f"{label}: its occlusion map has a KHR_texture_transform, which aobake does not apply: "
                         f"replaced by the baked AO")
            continue
        if info.index not in read:
            read[info.index] = _stored(scene, info.index)
        stored = read[info.index]
        uv = scene.part_texcoords(part, info.texCoord or 0)
        if stored is None or uv is None:
            notes.append(f"{label}: its occlusion map (or its TEXCOORD_{info.texCoord or 0}) can't be read: "
                         f"replaced by the baked AO")
            continue
        layout = plan.layouts[i]
        occlusion = _occlusion(stored[0], info)
        if own_texels(group, info, image, occlusion):
            texel = rasterize(layout.tri_uv * (width, height), width, height, strict=True).sample
            factor.reshape(-1)[texel] = occlusion.reshape(-1)[texel]
        else:
            corner_uv = uv[layout.vertex_map[layout.faces]]  # (F, 3, 2) the artist's UVs at our faces' corners
            texel, bary, tri = _inside(layout.tri_uv * (width, height), width, height)
            at = np.einsum("nk,nkc->nc", bary, corner_uv[layout.tri_face[tri]])
            factor.reshape(-1)[texel] = bilinear(occlusion, at)
        if part.material not in materials:
            materials.append(part.material)
    if not materials:
        return None if not notes else Multiplied(image.values, (), None, tuple(notes))
    known = np.isfinite(factor)
    if not known.all():
        _, iy, ix = nearest_covered(known)
        factor = factor[iy, ix]
    values = np.clip(image.values * factor, 0, 1).astype(np.float32)
    orm = None
    info = existing_occlusion(scene, materials[0])
    pixels, png = read[info.index]
    if len(materials) == 1 and group.texcoord == (info.texCoord or 0) and png and pixels.shape[:2] == values.shape:
        out = pixels.copy()  # the ORM case: the same texels; G, B and A kept bit for bit
        out[:, :, 0] = quantised(values, pixels.dtype)
        orm = encode_native(out, ".png")
    said = []
    for m in materials:
        how = "into R of a copy of its image" if orm is not None else f"on {group.name}'s layout"
        name = scene.document.gltf.materials[m].name
        said.append(f"material {m}{f' {name!r}' if name else ''}: its own occlusion map multiplied by the baked "
                    f"AO, {how}; --existing-occlusion replace writes the baked AO alone")
    return Multiplied(values, tuple(materials), orm, tuple(notes), tuple(said))


def own_texels(group, info, image: AoImage, occlusion: np.ndarray) -> bool:
    """Whether the baked image's texels are the artist map's own (its UV set, its size, no UDIM strip): a
    texel centre's UV is then its own, and a LINEAR read there is the texel itself."""
    return group.texcoord == (info.texCoord or 0) and not image.tiles and occlusion.shape == image.values.shape


def _stored(scene: Scene, texture: int):
    """(pixels as stored, (H, W, C) uint8/uint16/float, colours unassociated from alpha; whether a PNG) of a
    texture's image, or None where it can't be read."""
    blob, mime = image_bytes(scene.document, texture)
    if blob is None:
        return None
    png = blob[:8] == b"\x89PNG\r\n\x1a\n"
    try:
        return decode_native(blob, ".png" if png else ".jpg"), png
    except ValueError:
        return None


def _occlusion(pixels: np.ndarray, info) -> np.ndarray:
    """The occlusion glTF reads from stored ``pixels``: 1 + strength (R - 1), (H, W) float64."""
    r = pixels[:, :, 0].astype(np.float64)
    if np.issubdtype(pixels.dtype, np.integer):
        r /= np.iinfo(pixels.dtype).max
    strength = 1.0 if info.strength is None else float(info.strength)
    return 1.0 + strength * (np.clip(r, 0, 1) - 1.0)


def _inside(tri: np.ndarray, width: int, height: int):
    """(flat texel, barycentrics (M, 3), triangle) of every texel centre strictly inside a triangle of
    ``tri`` (T, 3, 2) in texel units."""
    hits = rasterize(tri, width, height, strict=True)
    x = hits.sample % width + 0.5
    y = hits.sample // width + 0.5
    a, b, c = tri[hits.tri, 0], tri[hits.tri, 1], tri[hits.tri, 2]
    den = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    den = np.where(den == 0, 1.0, den)
    u = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / den
    v = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / den
    return hits.sample, np.column_stack([u, v, 1 - u - v]), hits.tri
