"""Seams and chart rims measured as a viewer reads a map: ``benchmarks/rims.py`` and ``tests/test_rims.py``.

Two views of the same question, whether a map shows a line along its charts' borders:

- **By distance from the border** (``rim_bands``): a map's texels split by how far their centre lies from
  the chart border in texels (the layout's triangles rasterised at texel centres, no conservative reach):
  ``border`` (inside, within 2), ``near`` (2 to 4), ``interior`` (farther), and ``rim`` (outside every
  triangle, within 1.5: the conservative texels and the padding's first ring).  ``band_errors`` is a map's
  mean absolute difference from a reference map of the same layout in each band.
- **Across seams** (``seam_reads``): points of every UV seam (``sampling.seams``), read bilinearly from
  each side's texels as a viewer does.  On a ``smooth`` seam (one surface cut by the layout) both sides
  should read the same; on a ``hard`` one (a hard edge), each side what a ray-traced bake reads there.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from aobake.sampling.raster import rasterize
from aobake.sampling.seams import Seams, find_seams

SEAM_POINTS = (0.13, 0.37, 0.61, 0.87)  # where along each seam edge it is read (not where it is stitched)


def rim_bands(plan, g: int) -> dict[str, np.ndarray]:
    """(H, W) bool masks of image ``g``'s texels by distance from the chart border (the module's bands)."""
    group = plan.groups[g]
    tri = np.concatenate([plan.layouts[i].tri_uv for i in group.parts]) * (group.width, group.height)
    hits = rasterize(tri, group.width, group.height)
    inside = np.zeros(group.width * group.height, bool)
    inside[hits.sample] = True
    inside = inside.reshape(group.height, group.width)
    depth, out = distance_transform_edt(inside), distance_transform_edt(~inside)
    return {"border": inside & (depth <= 2), "near": inside & (depth > 2) & (depth <= 4),
            "interior": inside & (depth > 4), "rim": ~inside & (out <= 1.5)}


def band_errors(images, reference, plan) -> dict[str, float]:
    """Mean |map - reference| per band over every image (``AoImage`` or (H, W) arrays) of ``plan``."""
    sums: dict[str, list] = {}
    for g, (a, b) in enumerate(zip(images, reference)):
        a, b = getattr(a, "values", a), getattr(b, "values", b)
        for name, mask in rim_bands(plan, g).items():
            sums.setdefault(name, []).append(np.abs(a.astype(np.float64) - b)[mask])
    return {name: float(np.concatenate(v).mean()) if sum(map(len, v)) else float("nan") for name, v in sums.items()}


def seam_reads(scene, plan, normals: np.ndarray) -> Seams:
    """The seams of ``plan`` (``sampling.seams.find_seams``) at ``SEAM_POINTS`` along each edge, not at the
    points the stitching made agree, so a test reads what a viewer reads between those too."""
    return find_seams(scene, plan, normals, at=SEAM_POINTS)
