"""The cones fitted per scene to ray tracing on a few samples (``--fit-rays``, ``--quality best``):
the map's properties, its held-out guard, and its accuracy against a 1024-ray reference on real assets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import aobake
from aobake.estimators.fit import FIT_SAMPLES, fit_to_rays, monotone_map
from aobake.estimators.raytrace import lift_directions, raytrace_ao
from aobake.io.load import load_scene
from aobake.pipeline import resolve_radius
from aobake.core.settings import DEFAULTS
from aobake.sampling.vertices import vertex_samples
from aobake.tools.cli import main

from conftest import ROOT, asset


def test_the_map_is_monotone_keeps_zero_and_one_and_finds_a_known_curve():
    rng = np.random.default_rng(1)
    estimate = rng.random(5000)
    truth = np.clip(estimate ** 1.6 + rng.normal(0, 0.03, len(estimate)), 0, 1)  # the rays' noise
    x, y = monotone_map(estimate, truth)
    assert x[0] == 0 and y[0] == 0 and x[-1] == 1 and y[-1] == 1
    assert np.all(np.diff(x) >= 0) and np.all(np.diff(y) >= 0)
    fit = fit_to_rays(estimate, np.arange(len(estimate)), lambda rows: truth[rows], 256)
    assert fit.applied and fit.samples == FIT_SAMPLES and fit.held_out_after < 0.5 * fit.held_out_before
    grid = np.linspace(0, 1, 101)
    assert np.abs(fit(grid) - grid ** 1.6).max() < 0.05  # the curve, through the noise
    assert fit(np.array([0.0, 1.0])).tolist() == [0.0, 1.0]
    assert len(np.unique(np.round(fit(np.linspace(0.2, 0.8, 600)), 6))) > 300  # no flat steps: no banding


def test_a_fit_that_does_not_help_on_held_out_samples_is_not_applied():
    rng = np.random.default_rng(2)
    estimate = rng.random(4000)
    truth = np.clip(estimate + rng.normal(0, 0.05, len(estimate)), 0, 1)  # already right, but for noise
    fit = fit_to_rays(estimate, np.arange(len(estimate)), lambda rows: truth[rows], 256)
    assert fit.held_out_after >= fit.held_out_before - 0.002  # nothing to gain: at most noise
    exact = fit_to_rays(estimate, np.arange(len(estimate)), lambda rows: estimate[rows], 256)
    assert exact.held_out_before == 0 and not exact.applied  # (already the rays' answer: no map can help)
    assert np.array_equal(exact(estimate), estimate)
    few = fit_to_rays(estimate, np.arange(10), lambda rows: truth[rows], 256)
    assert not few.applied and np.array_equal(few(estimate), estimate)


def _reference(scene, rays=1024):
    samples = vertex_samples(scene)
    radius = resolve_radius(DEFAULTS, scene)
    ao = raytrace_ao(scene.vertices, scene.occluder_faces(False), samples.points, samples.normals, radius, rays,
                     samples.active, seed=1, lift=lift_directions(samples)).ao
    return ao, samples.active


@pytest.mark.parametrize("name", ["CesiumMilkTruck.glb", "teapot.obj"])
def test_quality_best_is_unbiased_against_the_ray_tracer(name):
    """The cones alone read the truck light by +0.043 (docs/accuracy.md); fitted, |bias| stays under 0.01
    and the error falls, on every asset of this test; the bake is deterministic."""
    scene = load_scene(asset(name))
    ref, active = _reference(scene)
    # (point samples: the estimators at the vertices, which the reference reads; --vertex-fit is tests/test_vertex_fit.py's)
    cones = aobake.compute_ao(scene, method="cones", vertex_fit="point").vertex_ao
    best = aobake.compute_ao(scene, quality="best", vertex_fit="point")
    fitted = best.vertex_ao
    assert best.report.counts["fits"][0]["applied"]
    err_cones, err_best = (cones - ref)[active], (fitted - ref)[active]
    assert abs(err_best.mean()) < 0.01 and np.abs(err_best).mean() < np.abs(err_cones).mean()
    assert np.corrcoef(fitted[active], ref[active])[0, 1] > 0.95
    assert np.array_equal(aobake.compute_ao(scene, quality="best", vertex_fit="point").vertex_ao, fitted)


def test_an_open_plane_stays_one_with_the_fit(tmp_path):
    import trimesh

    plane = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(
        np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], float), np.array([[0, 2, 1], [0, 3, 2]]), 0.05))
    path = tmp_path / "plane.ply"
    plane.export(path)
    baked = aobake.compute_ao(path, quality="best", radius=0.3)
    assert baked.vertex_ao.min() > 1 - 1e-6  # (the cones alone: 1 to 1e-9 at the plane's rim)


def test_the_fit_from_the_command_line(tmp_path):
    out, report = tmp_path / "o.glb", tmp_path / "r.json"
    blocks = str(ROOT / "samples" / "blocks.glb")
    done = CliRunner().invoke(main, ["bake", blocks, str(out), "--quality", "best", "--cones", "16", "-v",
                                     "--report", str(report)])  # a preset's method admits its own flags
    assert done.exit_code == 0, done.output
    data = json.loads(report.read_text())
    assert data["settings"]["fit_rays"] == 256 and data["settings"]["cones"] == 16
    assert data["counts"]["fits"] and "fit to 256-ray AO on" in done.output
    off = CliRunner().invoke(main, ["bake", blocks, str(out), "--quality", "best", "--fit-rays", "0", "--report",
                                    str(report)])
    assert off.exit_code == 0 and "fits" not in json.loads(report.read_text())["counts"]
    wrong = CliRunner().invoke(main, ["bake", blocks, str(tmp_path / "x.glb"), "--fit-rays", "64"])
    assert wrong.exit_code == 2 and "--fit-rays applies to --method cones" in wrong.output
    assert not (tmp_path / "x.glb").exists()
