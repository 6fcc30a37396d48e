"""The images of the maps beside AO (``--maps``): bent normals and thickness, texel by texel, made as the AO
images are (``texels.ao_images``: texel means, dilation, seams stitched), so each map lines up with the AO.

- **bent-normal**: (H, W, 3) in [0, 1], the unit bent normal v stored as 0.5 + 0.5 v (what a normal map
  holds).  ``normal_format`` "opengl" (default, glTF's): in the texel's MikkTSpace tangent frame, +Y green;
  "directx": the same with green flipped (Unreal and other DirectX-convention engines read it so; Unity
  reads +Y, as glTF); "object": the scene's own axes.
  After the texel means, each texel's vector is normalised again.  It is not stitched along UV seams as
  AO is: the tangent frames of a seam's two sides differ, so equal values there would be wrong ones.
- **thickness**: (H, W) in [0, 1] (white = the thickness distance or more).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from aobake.sampling.tangents import tangent_space
from aobake.sampling.texels import AoImage, TexelSamples, ao_images
from aobake.sampling.uv import UvPlan


def map_images(texels: TexelSamples, result, plan: UvPlan, settings) -> dict[str, tuple[AoImage, ...]]:
    """{map name: its images, one per ``plan`` group} of the maps ``result`` (an ``AoResult``) holds beside AO."""
    out = {}
    padding = settings.texture_padding
    if result.bent is not None:
        out["bent-normal"] = bent_images(texels, result.bent, plan, padding, settings.normal_format)
    if result.thickness is not None:
        out["thickness"] = ao_images(texels, result.thickness, plan, padding)
    return out


def bent_components(bent: np.ndarray, normals: np.ndarray, tangents: np.ndarray | None,
                    normal_format: str) -> np.ndarray:
    """(N, 3) the components a bent normal map stores of world ``bent`` normals: tangent space (``tangents``
    (N, 4) about ``normals``), green flipped for "directx", or as they are for "object"."""
    if normal_format == "object":
        return np.asarray(bent, np.float64)
    parts = tangent_space(bent, normals, tangents)
    if normal_format == "directx":
        parts[:, 1] = -parts[:, 1]
    return parts


def bent_images(texels: TexelSamples, bent: np.ndarray, plan: UvPlan, padding: int,
                normal_format: str) -> tuple[AoImage, ...]:
    """The bent normal images: each component's texel means (as AO's), renormalised, stored 0.5 + 0.5 v."""
    parts = bent_components(bent, texels.samples.normals, texels.tangents, normal_format)
    out = []
    for image in ao_images(dataclasses.replace(texels, seams=None), 0.5 + 0.5 * parts, plan, padding):
        v = 2.0 * image.values.astype(np.float64) - 1.0
        length = np.linalg.norm(v, axis=-1, keepdims=True)
        v = np.where(length > 1e-6, v / np.maximum(length, 1e-300), [0.0, 0.0, 1.0])
        out.append(AoImage((0.5 + 0.5 * v).astype(np.float32), image.covered, image.tiles))
    return tuple(out)
