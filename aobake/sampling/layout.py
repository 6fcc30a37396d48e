"""The UV layout of a baked primitive: the frozen type between the uv stage (``uv``, ``atlas``) and the
texel samples and writers, the helpers both sides read it with, and the texture stage's memory estimate
from the layouts' UV areas (``check_texture_memory``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core import budget
from aobake.io.scene import Part, Scene

TILE_SLACK = 1e-4           # UV units a triangle may poke out of its tile (rounding)


@dataclass(frozen=True)
class PartLayout:
    """The UVs one source primitive is baked on (shared by its instances).

    uv:         (n, 2) float64 per-vertex UVs to write (glTF convention, v down).
    faces:      (F, 3) int64 triangles into ``uv`` rows, in the file's winding,
                in the same order as the part's triangles in the scene.
    vertex_map: (n,) int64 the part's own vertex each UV vertex came from
                (identity for an existing set; xatlas splits vertices at seams).
    tri_uv:     (T, 3, 2) float64 triangle UVs in the unit tile, for baking (a
                triangle across a tile border appears once per tile it reaches).
    tri_face:   (T,) int64 the face of ``faces`` each row of ``tri_uv`` belongs to.
    """

    uv: np.ndarray
    faces: np.ndarray
    vertex_map: np.ndarray
    tri_uv: np.ndarray
    tri_face: np.ndarray


def wrap_into_tile(tri: np.ndarray):
    """(tri_uv, tri_face): triangles moved into the unit tile; one copy per tile border they cross."""
    tri = tri - np.floor(tri.min(axis=1) + TILE_SLACK)[:, None, :]
    faces = np.arange(len(tri))
    over = tri.max(axis=1) > 1 + TILE_SLACK  # (F, 2): reaches into the next tile in u / v
    pieces, owners = [tri], [faces]
    for du, dv, need in ((1, 0, over[:, 0]), (0, 1, over[:, 1]), (1, 1, over[:, 0] & over[:, 1])):
        if need.any():
            pieces.append(tri[need] - np.array([du, dv], np.float64))
            owners.append(faces[need])
    return np.concatenate(pieces), np.concatenate(owners)


def source_faces(scene: Scene, part: Part) -> np.ndarray:
    """A part's triangles in its own vertex indices and the file's winding."""
    faces = scene.part_faces(part)
    return faces[:, ::-1] if part.flipped else faces


def source_key(part: Part):
    """What identifies a source primitive (instances share it)."""
    return (part.mesh, part.primitive) if part.mesh is not None else ("part", part.vertex_offset)


def check_texture_memory(plan: UvPlan, supersample: int) -> None:
    """Estimate the texture stage's memory from the UV area each image's triangles cover; refuse if too much."""
    texels = samples = 0.0
    for group in plan.groups:
        area = 0.0
        for i in group.parts:
            t = plan.layouts[i].tri_uv
            e0, e1 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
            area += 0.5 * float(np.nansum(np.abs(e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0])))
        size = group.width * group.height
        texels += size
        samples += min(1.0, 1.2 * area) * size * supersample ** 2  # +20%: conservative edges, overlaps
    needed = samples * budget.BYTES_PER_TEXEL_SAMPLE + texels * budget.BYTES_PER_TEXEL
    factor = budget.fits_factor(needed)
    size = max(g.width for g in plan.groups) if plan.groups else 0
    smaller = 1 << max(3, int(np.floor(np.log2(max(size / np.sqrt(factor), 1)))))
    advice = (f"use --supersample {max(1, int(supersample / np.sqrt(factor)))}" if supersample > 1 else
              f"use --texture {smaller} or smaller")
    budget.require(needed, f"a {size}^2 texture bake ({samples:,.0f} samples)", advice)
