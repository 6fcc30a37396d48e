"""The grid's band values (aobake.fields.band): exact near surfaces; far from them, on a dense mesh's grid,
the odd nodes interpolated from the even ones, within the bound the module states, with the exact signs."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from aobake.fields import band
from aobake.fields.exact import ExactSdf
from aobake.fields.grid import build_grid
from aobake.geometry.taps import tap_heights


def _sphere_grid(monkeypatch, subdivisions=6, radius=1.0, ratio=1 / 12, exact_only=False):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    exact = ExactSdf(mesh.vertices, mesh.faces)
    monkeypatch.setattr(band, "MIN_NODES", 1 << 62 if exact_only else 0)
    grid = build_grid(exact, mesh.vertices, mesh.vertex_normals, tap_heights(radius, 5), ratio * radius)
    return mesh, exact, grid


def _nodes(grid):
    ijk = np.stack(np.unravel_index(np.arange(int(np.prod(grid.shape))), grid.shape, order="F"), axis=1)
    used = np.unique(grid.corners.ravel())
    key_of_value = np.empty(len(grid.values), np.int64)
    corner_keys = grid.cells[:, None] + band._keys(np.array([[i, j, k] for k in (0, 1) for j in (0, 1)
                                                             for i in (0, 1)]), np.asarray(grid.shape))[None]
    key_of_value[grid.corners.ravel()] = corner_keys.ravel()
    return ijk[key_of_value[used]], grid.values[used]


def test_far_nodes_of_a_dense_sphere_within_the_bound(monkeypatch):
    mesh, exact, grid = _sphere_grid(monkeypatch)
    assert band.dense_mesh(exact, grid.cell)
    searched = exact.queries
    ijk, values = _nodes(grid)
    local = ijk * grid.cell + grid.origin
    limit = 1.0 + 2 * grid.cell  # (build_grid's: the top tap plus two cells)
    truth = np.clip(exact.band(local, 1e9), -limit, limit)  # the polyhedron's own SDF
    error = np.abs(values - truth)
    interpolated = error > 0
    assert 0.2 < interpolated.mean() < 0.9, interpolated.mean()  # (so the bound below is tested)
    # midpoint interpolation over 2 cells of a sphere's field, |p| >= 1: at most 3 (2c)^2 / 8
    assert error.max() <= 1.5 * grid.cell ** 2, (error.max(), grid.cell)
    # every node within 4 cells of the surface is exact (FAR_CELLS = 6: no even neighbour nearer than 6, and
    # an odd node is at most sqrt 3 cells from them)
    near = np.abs(truth) < 4 * grid.cell
    assert near.mean() > 0.1 and not interpolated[near].any()
    assert (np.sign(values) == np.sign(truth)).all()
    assert searched < 0.7 * len(values)  # the far nodes were not searched


def test_ao_of_the_band_against_exact_nodes(monkeypatch):
    from aobake.estimators.calcao import calc_ao

    mesh, exact, interpolated = _sphere_grid(monkeypatch)
    *_, exact_grid = _sphere_grid(monkeypatch, exact_only=True)
    points, normals = mesh.vertices, mesh.vertex_normals
    a = calc_ao(interpolated, points, normals, 1.0).ao
    b = calc_ao(exact_grid, points, normals, 1.0).ao
    assert np.abs(a - b).max() < 2e-3


def test_coarse_meshes_keep_every_node_exact(monkeypatch):
    box = trimesh.creation.box(extents=[1, 1, 1])
    exact = ExactSdf(box.vertices, box.faces)
    monkeypatch.setattr(band, "MIN_NODES", 0)
    assert not band.dense_mesh(exact, 0.05)
    rng = np.random.default_rng(0)
    ijk = np.unique(rng.integers(0, 40, (5000, 3)), axis=0)
    origin = np.full(3, -1.0)
    np.testing.assert_array_equal(band.band_values(exact, ijk, origin, 0.05, 0.7),
                                  band._exact_values(exact, ijk, origin, 0.05, 0.7))
    assert exact.queries == 2 * len(ijk)


def test_far_nodes_beside_a_dense_cube_within_the_curvature_bound(monkeypatch):
    # round a cube's edges and corners the distance curves as 1/d: midpoint interpolation over 2 cells errs
    # by at most 3 (2c)^2 / (8 d) at distance d, which the far rule keeps under a third of a cell
    cube = trimesh.creation.box(extents=[1, 1, 1])
    for _ in range(6):
        cube = cube.subdivide()
    exact = ExactSdf(cube.vertices, cube.faces)
    monkeypatch.setattr(band, "MIN_NODES", 0)
    cell = 0.08
    assert band.dense_mesh(exact, cell)
    ijk = np.stack(np.meshgrid(*[np.arange(0, 42)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    origin = np.full(3, -1.68)
    values = band.band_values(exact, ijk, origin, cell, 1.0)
    truth = np.clip(exact.band(ijk * cell + origin, 1.0), -1.0, 1.0)
    off = np.abs(values - truth)
    interpolated = off > 0
    assert interpolated.mean() > 0.2
    assert (off[interpolated] <= 1.5 * cell ** 2 / np.abs(truth[interpolated]) + 1e-12).all()
    assert off.max() < cell / 3
    assert not interpolated[np.abs(truth) < 4 * cell].any()


def test_signs_where_two_dense_sheets_face_each_other(monkeypatch):
    # a thin gap between two dense plates, and a solid box beside them: interpolated nodes keep exact signs
    plate = trimesh.creation.box(extents=[2, 2, 0.1]).subdivide().subdivide().subdivide().subdivide()
    scene = trimesh.util.concatenate([plate, plate.copy().apply_translation([0, 0, 1.25])])
    exact = ExactSdf(scene.vertices, scene.faces)
    monkeypatch.setattr(band, "MIN_NODES", 0)
    monkeypatch.setattr(band, "DENSE_TRIANGLES", 0.0)
    cell = 0.05
    ijk = np.stack(np.meshgrid(*[np.arange(0, 60)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    origin = np.array([-1.5, -1.5, -0.925])  # (local: the fold between the sheets, z = 0, halfway between nodes)
    values = band.band_values(exact, ijk, origin, cell, 0.8)
    truth = np.clip(exact.band(ijk * cell + origin, 0.8), -0.8, 0.8)
    assert (values != truth).mean() > 0.05
    assert (np.sign(values) == np.sign(truth)).all()
    # the medial plane between the sheets, where the distance folds, is searched: no fold averaged away
    assert np.abs(values - truth).max() < cell / 4


def test_a_real_scans_ao_through_the_band_is_the_exact_bands(monkeypatch):
    # igea (a real scan, 269k triangles; the rule forced, as benchmarks/band.py does): calcAO through its
    # default grid (R/12) with the far nodes interpolated against the same grid with every node searched
    from aobake.estimators.calcao import calc_ao
    from aobake.io.load import load_scene
    from aobake.sampling.vertices import vertex_samples

    from conftest import asset

    scene = load_scene(asset("igea.ply"))
    samples = vertex_samples(scene)
    points, normals = samples.points[::4], samples.normals[::4]
    radius = 0.1 * scene.diagonal
    exact = ExactSdf(scene.vertices, scene.faces)
    monkeypatch.setattr(band, "DENSE_TRIANGLES", 0.0)
    ao = {}
    for interpolate in (False, True):
        monkeypatch.setattr(band, "MIN_NODES", 0 if interpolate else 1 << 62)
        searched = exact.queries
        grid = build_grid(exact, points, normals, tap_heights(radius, 5), radius / 12)
        ao[interpolate] = (calc_ao(grid, points, normals, radius).ao, exact.queries - searched)
    off = np.abs(ao[True][0] - ao[False][0])
    assert ao[True][1] < 0.8 * ao[False][1]  # (the far nodes were interpolated)
    assert off.mean() < 0.5 / 255 and off.max() < 0.03, (off.mean(), off.max())
