"""Every mesh of the corpus bakes, per vertex and to a texture; the grid converges to the exact SDF."""

from __future__ import annotations

import os

import numpy as np
import pytest

from aobake.fields import band as band_module
from aobake.fields.signs import NEAR_CELLS
from aobake.tools.accuracy import grid_errors
from aobake.io.gltf import open_document
from aobake.io.load import load_scene
from aobake.pipeline import bake
from aobake.core.settings import DEFAULTS

from conftest import MESH_FILES, asset, errors_of, validate


@pytest.mark.parametrize("name", MESH_FILES)
@pytest.mark.parametrize("method", ["auto", "cones"])
def test_every_asset_bakes(name, method, tmp_path):
    report = bake(asset(name), tmp_path / "out.glb", DEFAULTS.replace(method=method))
    ao = report.ao
    assert 0.0 <= ao["min"] <= ao["mean"] <= ao["max"] <= 1.0
    assert report.counts["samples"] > 0
    c = report.counts  # SDF values only where samples land: the grid's nodes, or the taps themselves
    assert 0 < c["sdf_values_computed"] <= c["grid_nodes_dense"]
    if c.get("tap_field"):
        assert c["sdf_values_computed"] <= c["grid_nodes_avoided"] + c["samples"]  # (+ turned normals' checks)
    assert (tmp_path / "out.glb").stat().st_size > 0


def test_auto_reads_the_taps_exactly_where_they_are_fewer_than_nodes():
    """method auto: spot's 3k vertices have fewer taps than their grid would have nodes, so the taps are
    read exactly (AO = method exact's, up to float32 distances); its 512^2 texels have more: the grid."""
    from aobake.backends import estimator_for
    from aobake.estimators.stage import evaluate
    from aobake.pipeline import resolve_radius
    from aobake.sampling.vertices import vertex_samples
    from aobake.fields.build import build_field
    from aobake.fields.grid import SdfGrid
    from aobake.fields.tapfield import TapField
    from aobake.sampling.texels import texel_samples
    from aobake.sampling.uv import plan_uvs

    scene = load_scene(asset("spot/spot_triangulated.obj"))
    samples = vertex_samples(scene)
    radius = resolve_radius(DEFAULTS, scene)
    ao = {}
    for method in ("auto", "exact", "grid"):
        settings = DEFAULTS.replace(method=method)
        occlusion = build_field(scene, samples, radius, settings)
        ao[method] = evaluate(estimator_for(settings), occlusion, samples, radius, settings).ao
        if method == "auto":
            assert isinstance(occlusion.field, TapField)
            assert occlusion.counts()["sdf_values_computed"] <= 5 * len(samples.points) < occlusion.field.nodes
    assert abs(ao["auto"] - ao["exact"]).max() < 1e-5
    assert abs(ao["grid"] - ao["exact"]).max() > 1e-3  # (so the comparison above can fail)
    settings = DEFAULTS.replace(texture=512)
    texels = texel_samples(scene, plan_uvs(scene, settings), samples.normals)
    assert isinstance(build_field(scene, texels.samples, radius, settings).field, SdfGrid)


@pytest.mark.parametrize("name", ["bunny.ply", "spot/spot_triangulated.obj", "CesiumMilkTruck.glb"])
def test_grid_converges_to_exact(name):
    ratios = [1 / 2, 1 / 4, 1 / 8, 1 / 16]
    rows = grid_errors(load_scene(asset(name)), ratios)[1:]
    assert all(r["finite"] for r in rows)
    means = [r["mean"] for r in rows]
    # trilinear error shrinks with the cell (first order at creases, second on smooth parts)
    assert all(b < a for a, b in zip(means, means[1:])), means
    # at 1/16 of R the mean error is far under one 8-bit step on these assets
    assert means[-1] < 1 / 255, means


def spy_on_grid_signs(monkeypatch):
    """Record, for every grid the bake builds: (its signs, the winding number's signs at its nodes, the
    share of nodes that were interpolated, the share whose winding number was computed)."""
    calls, real = [], band_module.grid_signs

    def spy(exact, ijk, distance, origin, cell):
        computed, winding = [0], exact.winding_number

        def counting(points):
            computed[0] += len(points)
            return winding(points)

        monkeypatch.setattr(exact, "winding_number", counting)
        signs = real(exact, ijk, distance, origin, cell)
        monkeypatch.setattr(exact, "winding_number", winding)
        free = (distance >= NEAR_CELLS * cell) & (ijk % 2 == 1).any(axis=1)
        calls.append((signs, exact.sign(ijk * cell + origin), free.mean(), computed[0] / max(len(ijk), 1)))
        return signs

    monkeypatch.setattr(band_module, "grid_signs", spy)
    return calls


@pytest.mark.parametrize("name", MESH_FILES)
def test_grid_signs_are_the_winding_numbers(name, tmp_path, monkeypatch):
    # the grid interpolates the winding number away from surfaces (fields.signs.grid_signs): the same signs as
    # computing it at every node, on every asset (open meshes, soups, inside-out shells, overlapping parts)
    calls = spy_on_grid_signs(monkeypatch)
    bake(asset(name), tmp_path / "out.glb", DEFAULTS.replace(method="grid"))
    assert calls
    for signs, expected, _, _ in calls:
        assert np.array_equal(signs, expected)


def test_grid_signs_interpolate_most_nodes_of_a_texture_bake(tmp_path, monkeypatch):
    calls = spy_on_grid_signs(monkeypatch)
    bake(asset("CesiumMilkTruck.glb"), tmp_path / "out.glb", DEFAULTS.replace(texture=512))
    signs, expected, interpolated, computed = calls[0]
    assert np.array_equal(signs, expected)
    assert interpolated > 0.5 and computed < 0.5  # (2048^2: 69% interpolated, 35% computed)


SLOW_LAYOUTS = {"derived/stanford-bunny_subdiv2_1.1M.ply"}  # xatlas: ~220 s (a derived benchmark mesh)


@pytest.mark.parametrize("name", MESH_FILES)
def test_every_asset_bakes_to_a_texture(name, tmp_path):
    if name in SLOW_LAYOUTS and os.environ.get("AOBAKE_SLOW_TESTS") != "1":
        pytest.skip("a new xatlas layout of 1.1M triangles takes minutes: AOBAKE_SLOW_TESTS=1 runs it")
    out = tmp_path / "out.glb"
    report = bake(asset(name), out, DEFAULTS.replace(texture=256))
    assert 0.0 <= report.ao["min"] <= report.ao["mean"] <= report.ao["max"] <= 1.0
    assert report.counts["images"] == len(report.uv) > 0
    assert report.counts["samples"] > 0
    doc = open_document(out)
    occluded = [m for m in doc.gltf.materials if m.occlusionTexture is not None]
    assert occluded, "no material names the AO texture"
    errors = {e for e in errors_of(validate(out)[0])}
    assert errors <= errors_of(validate(asset(name))[0]) if name.endswith((".gltf", ".glb")) else not errors
