"""The quality presets (``--quality``), and what each one evaluates, in words (the help, docs/quality.md)."""

from __future__ import annotations

from typing import Any

# Quality presets, chosen from the accuracy study (docs/accuracy.md): each is
# a set of settings applied over the defaults; explicit settings override them.
PRESETS: dict[str, dict[str, Any]] = {
    "draft": {"cell_ratio": 1 / 6},
    "default": {},
    "high": {"cell_ratio": 1 / 24},
    "exact": {"method": "exact"},
    "best": {"method": "cones", "fit_rays": 256, "hidden_rays": 64},
}
PRESET_EVALUATES = {  # what each preset evaluates, in words (``--quality``'s help, docs/quality.md)
    "draft": "calcAO through the field --method auto reads: the sparse SDF grid at cell R/6, or the exact SDF at "
             "the taps where they are fewer than the grid's nodes (small vertex bakes)",
    "default": "the same at cell R/12 (the defaults)",
    "high": "the same at cell R/24",
    "exact": "calcAO on the exact mesh SDF at every tap",
    "best": "the cones (9 cones x 4 reads) through that field at R/12, their level fitted per scene to 256-ray "
            "tracing on 2,048 samples; 64 rays a hidden sample",
}
HIDDEN_NOTE = ("Every preset ray traces the samples no field can see (inside another solid, under a layer nearer "
               "than the first tap: 16 rays a texel, 64 a vertex) instead of reading the field there; --hidden-rays "
               "0 gives the field's answer everywhere (exact: the formula on the exact SDF at every sample).")
