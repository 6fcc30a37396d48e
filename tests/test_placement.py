"""A bake is a function of the asset: the same AO wherever it stands, and the same bytes with any threads.

The whole input moved by 1e6, scaled by 1e-3 or by 1e3 (and moved) bakes to the same 8-bit AO within one
step, per vertex and per texel, for every estimator, the samples a field can't see (ray traced) included:
nothing a bake decides or draws may depend on where the asset stands (a grid in world units, a tolerance
in world units, a float32 of world coordinates).  Placements where the input itself is resolved no finer
than float32 (scaled by 1e-3 and moved by 1e6: 2e-8 of its size) are not asked for: the layout generator
and the ray tracer work in float32.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import aobake
from aobake.io.load import load_scene

from conftest import asset

PLACEMENTS = [(1.0, 1e6), (1e-3, 0.0), (1e3, 1e6)]  # (scale, offset) of every coordinate
ESTIMATORS = {"calcAO": {}, "cones": {"method": "cones"}, "best": {"quality": "best"},
              "raytrace": {"method": "raytrace", "rays": 16}}


def placed(scene, scale: float, offset: float):
    return dataclasses.replace(scene, vertices=scene.vertices * scale + offset)


def steps(baked) -> np.ndarray:
    """The bake's AO as the 8-bit steps a file holds: per vertex, or every texel of every image."""
    if baked.vertex_ao is not None:
        return np.round(baked.vertex_ao * 255)
    return np.concatenate([np.round(np.asarray(image.values, np.float64) * 255).ravel() for image in baked.images])


def assert_same_anywhere(scene, **settings):
    here = aobake.compute_ao(scene, **settings)
    for scale, offset in PLACEMENTS:
        there = aobake.compute_ao(placed(scene, scale, offset), **settings)
        differ = np.abs(steps(here) - steps(there))
        assert differ.max() <= 1, (scale, offset, int((differ > 1).sum()), differ.max())
    return here


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_vertex_ao_is_the_same_wherever_the_asset_stands(estimator):
    """The teapot's parts pass into one another: 161 of its vertices lie inside another part, hidden from
    any field and ray traced.  Drawn from a cell of a world grid, their rays changed when it moved by 1e6
    (128 vertices, up to 24 steps)."""
    here = assert_same_anywhere(load_scene(asset("teapot.obj")), **ESTIMATORS[estimator])
    if estimator != "raytrace":
        assert here.report.counts["hidden_samples_ray_traced"] > 100


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_texel_ao_is_the_same_wherever_the_asset_stands(estimator):
    """A generated layout: the teapot, hidden texels on its parts' rims."""
    teapot = assert_same_anywhere(load_scene(asset("teapot.obj")), texture=64, uv="generate",
                                  **ESTIMATORS[estimator])
    if estimator != "raytrace":
        assert teapot.report.counts["hidden_samples_ray_traced"] > 0


def test_a_models_own_uvs_are_stitched_the_same_wherever_it_stands():
    """spot's own UVs, their seams stitched: the seams were found with a step of the largest coordinate's
    size, so moved by 1e6 it stitched edges it does not have (at 256^2, 4,154 texels up to 61 steps; at
    64^2, 479 up to 170)."""
    assert_same_anywhere(load_scene(asset("spot/spot_triangulated.obj")), texture=64)


def test_a_scan_scaled_small_keeps_every_normal():
    """The bunny scaled by 1e-3 has faces of 1e-12 square units: a threshold in world units took the
    normals of two vertices, and the ray tracer, whose rays came in one sequence, drew other rays for
    12,808 others.  Its vertex AO is the same, ray traced too."""
    scene = load_scene(asset("stanford-bunny.obj"))
    small = placed(scene, 1e-3, 0.0)
    for settings in ({}, {"method": "raytrace", "rays": 4}):
        assert np.array_equal(steps(aobake.compute_ao(scene, **settings)),
                              steps(aobake.compute_ao(small, **settings)))


def test_the_same_bake_with_one_thread_or_two_writes_the_same_bytes(tmp_path, monkeypatch):
    """numba's threads and the ray tracer's (one a core) share the work out; the result is the same."""
    import numba

    from aobake.core import jit
    from aobake.geometry import rays

    monkeypatch.setattr(jit, "SMALL", 0)  # every kernel compiled, parallel, at this size too
    source = asset("teapot.obj")
    out = {}
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        monkeypatch.setattr(rays.os, "cpu_count", lambda: threads)
        monkeypatch.setattr(rays, "BLOCK_RAYS", 1 << 10)  # (so that this small bake's rays do split)
        for kind, settings in (("vertex", {}), ("texture", {"texture": 64, "uv": "generate"}),
                               ("raytrace", {"method": "raytrace", "rays": 16})):
            folder = tmp_path / f"{kind}{threads}"
            folder.mkdir()
            aobake.bake(source, folder / "o.glb", **settings)
            out[kind, threads] = (folder / "o.glb").read_bytes()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for kind in ("vertex", "texture", "raytrace"):
        assert out[kind, 1] == out[kind, 2], kind


@pytest.mark.parametrize("settings", [{"texture": 128}, {}], ids=["texels", "vertices"])
def test_samples_at_one_point_along_one_normal_get_one_answer(settings):
    """Texels of two charts that clamp to one corner, and the copies of a split vertex, sample one point:
    along the same normal they get the same AO, ray traced ones too (the same key, the same rays).  The
    truck's parts sink into one another: many of its such samples are hidden and ray traced."""
    from aobake.core.settings import DEFAULTS
    from aobake.pipeline import _compute
    from aobake.report import Clock
    from aobake.sampling.vertices import groups_of_equal_rows

    done = _compute(load_scene(asset("CesiumMilkTruck.glb")), DEFAULTS.replace(**settings), Clock(None))
    samples = done.samples
    group = groups_of_equal_rows(np.column_stack([samples.points, samples.normals]))
    shared = np.bincount(group)[group] > 1
    assert shared.sum() > 100 and done.result.hidden > 100
    ao = done.result.ao
    for g in np.unique(group[shared]):
        assert np.ptp(ao[group == g]) == 0, g
