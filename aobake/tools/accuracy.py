"""Grid against exact: the discretisation error of a vertex bake, per cell size."""

from __future__ import annotations

import time

import numpy as np

from aobake.estimators.calcao import calc_ao
from aobake.geometry.taps import tap_heights
from aobake.io.scene import Scene
from aobake.pipeline import resolve_radius
from aobake.sampling.vertices import vertex_samples
from aobake.fields.exact import ExactSdf
from aobake.fields.grid import build_grid
from aobake.core.settings import DEFAULTS, BakeSettings


def grid_errors(scene: Scene, ratios, settings: BakeSettings = DEFAULTS) -> list[dict]:
    """For each cell ratio: mean, p99 and max |AO_grid - AO_exact| over vertices, and seconds taken.

    The first row (ratio None) is the exact evaluation itself.
    """
    s = vertex_samples(scene)
    radius = resolve_radius(settings, scene)
    kw = dict(taps=settings.taps, falloff=settings.falloff, strength=settings.strength, active=s.active)
    exact = ExactSdf(scene.vertices, scene.faces)
    t0 = time.perf_counter()
    ref = calc_ao(exact, s.points, s.normals, radius, **kw).ao[s.active]
    rows = [{"ratio": None, "seconds": time.perf_counter() - t0, "mean": 0.0, "p99": 0.0, "max": 0.0}]
    heights = tap_heights(radius, settings.taps)
    for ratio in ratios:
        t0 = time.perf_counter()
        grid = build_grid(exact, s.points[s.active], s.normals[s.active], heights, ratio * radius)
        got = calc_ao(grid, s.points, s.normals, radius, **kw).ao[s.active]
        err = np.abs(got - ref)
        rows.append({"ratio": ratio, "seconds": time.perf_counter() - t0, "mean": float(err.mean()),
                     "p99": float(np.percentile(err, 99)), "max": float(err.max()),
                     "finite": bool(np.isfinite(got).all())})
    return rows
