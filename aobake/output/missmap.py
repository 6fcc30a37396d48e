"""``--miss-map FILE.png``: where a high-to-low texture bake's projection hit, fell back or missed.

One RGB PNG per AO image, on the same layout: red where a texel's rays found nothing (AO 1), yellow where
they fell back to the nearest high-poly point, grey where they hit, black where no triangle covers the
texel: the image artists use to fix a cage or a ray distance.  A texel takes its worst sample's colour.
Several images are written as ``FILE_<image>.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.io.files import Written, commit_files
from aobake.io.image import encode_png
from aobake.sampling.udim import tile_slices

COLORS = np.array([[0.0, 0.0, 0.0], [0.35, 0.35, 0.35], [1.0, 0.85, 0.0], [1.0, 0.0, 0.0]])  # none, hit, fallback, miss


def miss_map_paths(path: Path, names: list[str]) -> list[Path]:
    path = Path(path)
    if len(names) == 1:
        return [path]
    return [path.with_name(f"{path.stem}_{name}{path.suffix}") for name in names]


def write_miss_map(path: Path, texels, projection, plan, protected=()) -> Written:
    """The miss map of each image of ``plan`` (its ``texels`` and their ``projection``), committed at once."""
    status = np.where(projection.missed, 3, np.where(projection.fallback, 2, np.where(projection.hit, 1, 0)))
    files = {}
    baked = [(g, group) for g, group in enumerate(plan.groups) if group.parts]
    for target, (g, group) in zip(miss_map_paths(path, [group.name for _, group in baked]), baked):
        mine = texels.image == g
        worst = np.zeros(group.width * group.height, np.int64)
        np.maximum.at(worst, texels.texel[mine], status[mine])
        image = COLORS[worst].reshape(group.height, group.width, 3)
        for udim, cols in tile_slices(group.width, group.tiles or (None,)):  # a UDIM image's: one file a tile
            name = target if udim is None else target.with_name(f"{target.stem}.{udim}{target.suffix}")
            files[name] = encode_png(image[:, cols])
    return commit_files(files, (), (), protected)
