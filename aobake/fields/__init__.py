"""Distance fields: how far the nearest occluding surface is, at any point an estimator asks about.

A field (``Field``) is a callable from (N, 3) world points to (N,) signed distances, negative inside
(``exact.py`` owns the convention).  ``exact.ExactSdf`` answers anywhere; ``grid.SdfGrid`` interpolates
exact values stored at the cells the taps land in; ``tapfield.TapField`` reads the exact SDF at the taps
themselves.  ``build.build_field`` is the stage: it picks the field ``registry.FIELDS`` names for the
bake's method and returns an ``occlusion.Occlusion``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Field(Protocol):
    """Signed distances at world points; ``counts()`` gives its figures for the bake report.

    exact_at_taps: its values are exact wherever calcAO reads them (no extra cells for turned normals, no
                   thin-wall check); an interpolating field says False and offers ``extended``.
    """

    exact_at_taps: bool

    def __call__(self, points: np.ndarray) -> np.ndarray: ...

    def counts(self) -> dict: ...
