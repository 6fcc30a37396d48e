"""The cone estimator (--method cones) against its oracles: the calcao.md cases, re-derived for the cone set."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import aobake
from aobake.estimators.cones import cone_ao, disc
from aobake.estimators.raytrace import raytrace_ao
from aobake.fields.exact import ExactSdf
from aobake.geometry.taps import cone_set, cone_steps, tap_pattern
from aobake.io.load import load_scene
from aobake.sampling.vertices import vertex_samples
from aobake.tools.cli import main

from conftest import ASSETS, ROOT, box_mesh, errors_of, validate

UP = np.array([[0.0, 1.0, 0.0]])
ORIGIN = np.zeros((1, 3))


def test_the_cone_set_is_cosine_weighted_and_stays_above_the_tangent_plane():
    for count in (4, 9, 16, 64):
        axes, weights, alpha = cone_set(count)
        assert np.allclose(np.linalg.norm(axes, axis=1), 1) and np.all(axes[:, 2] > 0)
        assert weights.sum() == pytest.approx(1.0)
        assert np.all(np.arccos(axes[:, 2]) + alpha <= np.pi / 2 + 1e-12) and np.all(alpha > 0)
        # the cosine-weighted mean of the axes' cos(theta) is that of the hemisphere, 2/3
        assert np.sum(weights * axes[:, 2]) == pytest.approx(2 / 3, abs=0.5 / count)


def test_disc_share():
    assert disc(np.array([-2.0, -1.0, 0.0, 1.0, 3.0])) == pytest.approx([0, 0, 0.5, 1, 1])
    x = np.linspace(-1, 1, 101)
    assert np.all(np.diff(disc(x)) > 0)  # monotone: a nearer surface never uncovers the disc


def test_open_plane_gives_one_exactly():
    for cones in (4, 16, 32):
        assert cone_ao(lambda p: p[:, 1], ORIGIN, UP, 0.13, cones=cones).ao == [1.0]


@pytest.mark.parametrize("x", [0.01, 0.04, 0.1, 0.3])
def test_foot_of_a_wall_is_the_cone_sets_closed_form(x):
    """A point on a floor (y = 0) at distance x from a wall (the half-space X > x): at each tap the nearest
    surface is the floor at its height or the wall at x minus its X, whichever is nearer."""
    radius, cones, steps = 0.13, 16, 6
    got = cone_ao(lambda p: np.minimum(p[:, 1], x - p[:, 0]), ORIGIN, UP, radius, cones=cones, steps=steps).ao[0]
    axes, weights, alpha = cone_set(cones)
    # the frame of UP: tangent = UP x (1, 0, 0) = (0, 0, -1), bitangent = UP x tangent = (-1, 0, 0)
    world = axes[:, 0:1] * [0, 0, -1] + axes[:, 1:2] * [-1, 0, 0] + axes[:, 2:3] * [0, 1, 0]
    want = 0.0
    for k in range(cones):
        shares = []
        for t in cone_steps(radius, steps):
            tap = t * world[k]
            d = min(tap[1], x - tap[0])
            u = np.clip(d / (t * np.sin(alpha[k])), -1, 1)
            shares.append(1 - (np.arccos(u) - u * np.sqrt(1 - u * u)) / np.pi)
        want += weights[k] * min(shares)
    assert got == pytest.approx(want, abs=1e-12)
    assert (got < 1.0) == (x < radius)  # the wall is seen where it is within R


def test_adding_geometry_never_raises_ao_and_scale_and_offset_do_not_matter():
    box = box_mesh((0, 0, 0), (1, 1, 1))
    extra = box_mesh((1.05, 0, 0), (1.6, 0.8, 1))
    s = vertex_samples(load_scene(_write(box)))
    alone = ExactSdf(box.vertices, box.faces)
    both = trimesh.util.concatenate([box, extra])
    with_extra = ExactSdf(both.vertices, both.faces)
    a = cone_ao(alone, s.points, s.normals, 0.3).ao
    b = cone_ao(with_extra, s.points, s.normals, 0.3).ao
    assert np.all(b <= a + 1e-12) and (b < a - 0.01).any()
    k, shift = 7.5, np.array([1e4, -3e3, 250.0])
    moved = ExactSdf(box.vertices * k + shift, box.faces)
    c = cone_ao(moved, s.points * k + shift, s.normals, 0.3 * k).ao
    np.testing.assert_allclose(c, a, atol=1e-9)


def _write(mesh):
    """``mesh`` as a PLY file of its own, for aobake's loader."""
    import tempfile
    from pathlib import Path

    out = Path(tempfile.mkdtemp()) / "m.ply"
    mesh.export(out)
    return out


def test_a_corner_and_a_slot_are_close_to_ray_traced_ao():
    """Constructed scenes against the ray tracer (4096 rays): the floor of a slot of width w, and the
    inside corner of two walls, at points along the floor."""
    floor = box_mesh((-3, -1, -3), (3, 0, 3))
    slot = trimesh.util.concatenate([floor, box_mesh((-3, 0, -3), (-0.1, 1, 3)), box_mesh((0.1, 0, -3), (3, 1, 3))])
    corner = trimesh.util.concatenate([floor, box_mesh((0, 0, -3), (3, 1, 3)), box_mesh((-3, 0, 0), (3, 1, 3))])
    for mesh, points in [(slot, np.column_stack([np.linspace(-0.08, 0.08, 9), np.zeros(9), np.zeros(9)])),
                         (corner, np.column_stack([-np.geomspace(0.01, 0.5, 9), np.zeros(9), -np.geomspace(0.01, 0.5, 9)]))]:
        normals = np.tile([0.0, 1.0, 0.0], (len(points), 1))
        exact = ExactSdf(mesh.vertices, mesh.faces)
        cones = cone_ao(exact, points, normals, 0.3, cones=32, steps=8).ao
        rays = raytrace_ao(mesh.vertices, mesh.faces, points, normals, 0.3, rays=4096).ao
        assert np.abs(cones - rays).mean() < 0.02, (cones, rays)  # (measured: 0.008 and 0.005)
        assert np.abs(cones - rays).max() < 0.05


def test_the_grid_holds_every_cone_tap_and_reads_as_the_exact_field():
    mesh = trimesh.load(ASSETS / "stanford-bunny.obj", force="mesh") if (ASSETS / "stanford-bunny.obj").exists() \
        else trimesh.creation.torus(1.0, 0.4)
    from aobake.core.settings import DEFAULTS
    from aobake.fields.grid import grid_field

    settings = DEFAULTS.replace(method="cones", cones=16, cone_steps=6)
    s = vertex_samples(load_scene(_write(mesh)))
    exact = ExactSdf(mesh.vertices, mesh.faces, band=True)
    radius = 0.1 * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    grid = grid_field(exact, s.points, s.normals, radius, settings)
    pattern = tap_pattern(s.normals, radius, settings)
    assert pattern.count == settings.cones + 1 and np.array_equal(pattern.direction(0), s.normals)
    kw = dict(cones=settings.cones, steps=settings.cone_steps)
    g = cone_ao(grid, s.points, s.normals, radius, **kw).ao  # no tap outside the grid's cells (it would raise)
    pick = np.arange(0, len(s.points), 17)
    e = cone_ao(exact, s.points[pick], s.normals[pick], radius, **kw).ao
    g = g[pick]
    assert np.abs(g - e).mean() < 1 / 255 and np.all((g >= 0) & (g <= 1))


def test_quality_best_bakes_with_the_cones_from_the_command_line(tmp_path):
    out, report = tmp_path / "best.glb", tmp_path / "r.json"
    done = CliRunner().invoke(main, ["bake", str(ROOT / "samples" / "blocks.glb"), str(out), "--quality", "best",
                                     "--texture", "256", "--report", str(report)])
    assert done.exit_code == 0, done.output
    data = json.loads(report.read_text())
    assert data["settings"]["method"] == "cones" and data["settings"]["cones"] == 9
    assert "hidden_samples_ray_traced" in data["counts"]
    assert errors_of(validate(out)[0]) == set()
    wrong = CliRunner().invoke(main, ["bake", str(ROOT / "samples" / "blocks.glb"), str(tmp_path / "x.glb"),
                                      "--cones", "16"])
    assert wrong.exit_code == 2 and "--cones applies to --method cones" in wrong.output
    assert not (tmp_path / "x.glb").exists()
