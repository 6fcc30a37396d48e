"""The accuracy instrument: error measures on known cases, the ray-traced reference against closed-form
visibility, probes, presets, and the study command end to end on a small asset."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from aobake.estimators.calcao import calc_ao
from aobake.geometry.taps import probe_directions, tap_heights
from aobake.tools.cli import main
from aobake.core.errors import SettingsError
from aobake.pipeline import bake
from aobake.estimators.raytrace import cosine_directions, raytrace_ao
from aobake.core.settings import DEFAULTS, PRESETS, settings_from_mapping
from aobake.tools.study import discretisation_error, model_error, reference_noise

from conftest import ROOT, box_mesh

SAMPLE = ROOT / "samples" / "blocks.glb"
UP = np.array([[0.0, 1.0, 0.0]])


def test_discretisation_error_on_known_values():
    e = discretisation_error([0.0, 0.5, 1.0, 0.2], [0.0, 0.4, 1.0, 0.2])
    assert e["mean"] == pytest.approx(0.025) and e["max"] == pytest.approx(0.1)
    assert e["p99"] == pytest.approx(np.percentile([0, 0.1, 0, 0], 99))


def test_model_error_on_known_values():
    ref = np.linspace(0, 1, 11)
    shifted = model_error(ref * 0.5 + 0.1, ref)
    assert shifted["corr"] == pytest.approx(1.0)
    assert shifted["bias"] == pytest.approx(np.mean(0.1 - 0.5 * ref))
    assert shifted["mae"] == pytest.approx(np.mean(np.abs(0.1 - 0.5 * ref)))
    assert model_error(1 - ref, ref)["corr"] == pytest.approx(-1.0)
    assert reference_noise(np.array([0.5, 0.5]), 100) == pytest.approx(0.05)
    assert reference_noise(np.array([0.0, 1.0]), 100) == 0.0


def _visibility(boxes, point, rays=4096):
    meshes = [box_mesh(lo, hi) for lo, hi in boxes]
    verts = np.concatenate([m.vertices for m in meshes])
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets)])
    return raytrace_ao(verts, faces, np.array([point], float), UP, 1.0, rays).ao[0]


# Big solids around a point: the floor top at y = 0, walls at x = 0 and z = 0.
FLOOR = ((-100, -1, -100), (100, 0, 100))
WALL_X = ((-100, -1, -100), (0, 100, 100))   # occupies x < 0
WALL_Z = ((-100, -1, -100), (100, 100, 0))   # occupies z < 0


@pytest.mark.parametrize("boxes,point,expected", [
    ([FLOOR], (0.0, 0.0, 0.0), 1.0),                            # an isolated plane sees everything
    ([FLOOR, WALL_X], (1e-6, 0.0, 5.0), 0.5),                   # foot of a wall: half the hemisphere
    ([FLOOR, WALL_X, WALL_Z], (1e-6, 0.0, 1e-6), 0.25),         # a three-wall corner: a quarter
])
def test_raytrace_matches_closed_form_visibility(boxes, point, expected):
    rays = 4096
    got = _visibility(boxes, point, rays)
    sigma = np.sqrt(expected * (1 - expected) / rays)  # plain Monte Carlo; stratified rays do better
    assert abs(got - expected) <= 4 * sigma + 1e-12, (got, expected, sigma)


def test_cosine_directions_are_cosine_distributed():
    rng = np.random.default_rng(0)
    d = cosine_directions(np.tile([0.0, 0.0, 1.0], (1, 1)), 40000, rng)[0]
    assert np.allclose(np.linalg.norm(d, axis=1), 1)
    assert (d[:, 2] >= 0).all()
    # for p(w) = cos / pi: E[cos] = 2/3, E[cos^2] = 1/2
    assert d[:, 2].mean() == pytest.approx(2 / 3, abs=3e-3)
    assert (d[:, 2] ** 2).mean() == pytest.approx(1 / 2, abs=3e-3)


def test_raytrace_without_embreex_is_a_clear_error(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def no_embree(name, *args, **kwargs):
        if name.startswith("embreex"):
            raise ImportError("no embreex")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_embree)
    with pytest.raises(SettingsError, match=r"pip install embreex"):
        bake(SAMPLE, tmp_path / "o.glb", DEFAULTS.replace(method="raytrace"))
    assert not any(tmp_path.iterdir())


def test_raytrace_bake_of_the_sample(tmp_path):
    report = bake(SAMPLE, tmp_path / "o.glb", DEFAULTS.replace(method="raytrace", rays=16, vertex_fit="point"))
    assert 0 <= report.ao["min"] <= report.ao["mean"] <= report.ao["max"] <= 1
    assert report.counts["field_evaluations"] == 16 * report.counts["samples"]


def test_probe_directions_cover_the_hemisphere():
    normals = np.array([[0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    for probes in (1, 5, 9):
        dirs, weights = probe_directions(normals, probes)
        assert dirs.shape == (probes, 2, 3) and weights.sum() == pytest.approx(1)
        assert np.allclose(np.linalg.norm(dirs, axis=2), 1)
        assert ((dirs * normals[None]).sum(axis=2) > 0.49).all()  # all within 60 degrees of the normal


def test_probes_follow_the_closed_form_beside_a_wall():
    x = 0.05  # a wall occupying X > x, floor at y = 0
    field = lambda p: np.minimum(p[:, 1], x - p[:, 0])
    dirs, weights = probe_directions(UP, 5)
    h, a = tap_heights(0.13, 5), 0.95 ** np.arange(5)
    expected = 0.0
    for d, w in zip(dirs[:, 0], weights):
        taps = h[:, None] * d[None, :]
        # a tilted probe compares with h cos(tilt), its tap's height over the plane
        occ = np.sum(np.maximum(h * d[1] - np.minimum(taps[:, 1], x - taps[:, 0]), 0) * a)
        expected += w * np.clip(1 - 3 * occ, 0, 1)
    got = calc_ao(field, np.zeros((1, 3)), UP, 0.13, probes=5).ao[0]
    assert got == pytest.approx(expected, abs=1e-12)
    assert calc_ao(lambda p: p[:, 1], np.zeros((1, 3)), UP, 0.13, probes=9).ao[0] == pytest.approx(1.0)


def test_presets_apply_and_flags_override():
    assert settings_from_mapping({"quality": "high"}).cell_ratio == PRESETS["high"]["cell_ratio"]
    assert settings_from_mapping({"quality": "exact"}).method == "exact"
    assert settings_from_mapping({"quality": "high", "cell_ratio": 0.5}).cell_ratio == 0.5
    with pytest.raises(SettingsError, match="quality"):
        settings_from_mapping({"quality": "ultra"})


def test_quality_flag(tmp_path):
    report = tmp_path / "r.json"
    result = CliRunner().invoke(main, ["bake", str(SAMPLE), str(tmp_path / "o.glb"), "--quality", "draft",
                                       "--report", str(report)])
    assert result.exit_code == 0, result.output
    assert json.loads(report.read_text())["settings"]["cell_ratio"] == pytest.approx(PRESETS["draft"]["cell_ratio"])
    result = CliRunner().invoke(main, ["bake", str(SAMPLE), str(tmp_path / "p.glb"), "--quality", "draft",
                                       "--cell-ratio", "0.25", "--report", str(report)])
    assert json.loads(report.read_text())["settings"]["cell_ratio"] == 0.25


def test_bench_runs_a_reduced_sweep(tmp_path):
    """The study command end to end on the sample (its figures are not asserted)."""
    out, plot = tmp_path / "study.json", tmp_path / "curve.png"
    result = CliRunner().invoke(main, ["bench", str(SAMPLE), "--quick", "--rays", "64", "--json", str(out),
                                       "--plot", str(plot)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert [r["label"] for r in data["rows"]] == ["cell R/6", "default", "exact", "raytrace 16"]
    assert all(r["wall"] > 0 and r["peak_mib"] > 0 and "sdf" in r["stages"] for r in data["rows"])
    assert data["rows"][2]["discretisation"]["max"] == 0.0  # exact against itself
    assert "| setting |" in result.stdout and plot.stat().st_size > 0


def test_bench_on_a_texture(tmp_path):
    result = CliRunner().invoke(main, ["bench", str(SAMPLE), "--quick", "--texture", "64", "--rays", "16"])
    assert result.exit_code == 0, result.output
    assert "texels" in result.stdout
