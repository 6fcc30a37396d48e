"""calcAO against the analytic oracles of calcao.md (exact fields, 5 taps, s = 1)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from aobake.estimators.calcao import calc_ao
from aobake.geometry.taps import tap_heights
from aobake.fields.exact import ExactSdf
from aobake.fields.grid import build_grid

from conftest import ASSETS, box_mesh

H = np.array([0.01, 0.04, 0.07, 0.10, 0.13])
A = 0.95 ** np.arange(5)
UP = np.array([[0.0, 1.0, 0.0]])
ORIGIN = np.zeros((1, 3))


def ao_of(field, points=ORIGIN, normals=UP, radius=0.13, **kw):
    return calc_ao(field, points, normals, radius, **kw).ao


def test_tap_heights_are_the_originals():
    assert np.allclose(tap_heights(0.13, 5), H)
    assert np.isclose(tap_heights(2.0, 9)[-1], 2.0)


def test_plane_is_unoccluded_exactly():
    assert ao_of(lambda p: p[:, 1]) == [1.0]


@pytest.mark.parametrize("x", [0.005, 0.03, 0.06, 0.1, 0.2])
def test_floor_next_to_wall(x):
    field = lambda p: np.minimum(p[:, 1], x - p[:, 0])  # wall occupies X > x
    occ = np.sum(np.maximum(H - x, 0) * A)
    expected = np.clip(1 - 3 * occ, 0, 1)
    # the wall also lies along the normal's side: horizontal distance stays x for every tap
    assert ao_of(field, normals=UP) == pytest.approx([expected], abs=1e-12)


@pytest.mark.parametrize("g", [0.135, 0.2, 0.3])
def test_floor_under_ceiling(g):
    field = lambda p: np.minimum(p[:, 1], g - p[:, 1])
    # calcao.md: occ = sum max(2 h_i - g, 0) 0.95^i while the taps stay below the ceiling
    occ = np.sum(np.maximum(2 * H - g, 0) * A)
    expected = np.clip(1 - 3 * occ, 0, 1)
    assert ao_of(field) == pytest.approx([expected], abs=1e-12)


def test_inside_a_slab_needs_the_sign():
    g, t = 0.05, 0.05  # slab from y = 0.05 to 0.10 above the floor

    def signed(p):
        y = p[:, 1]
        below = np.minimum(y, g - y)
        inside = -np.minimum(y - g, g + t - y)
        above = y - (g + t)
        return np.where(y < g, below, np.where(y <= g + t, inside, np.minimum(above, y)))

    d = signed(H[:, None] * UP)
    assert (d[(H > g) & (H < g + t)] < 0).all()
    occ = np.sum(np.maximum(H - d, 0) * A)
    assert ao_of(signed) == pytest.approx([np.clip(1 - 3 * occ, 0, 1)], abs=1e-12)
    unsigned = ao_of(lambda p: np.abs(signed(p)))
    assert unsigned[0] > ao_of(signed)[0]  # an unsigned field under-occludes


def reference_calc_ao(field, p, n, radius, taps=5, falloff=0.95, strength=3.0):
    """calcAO written plainly, one point at a time, with no early stop."""
    s = radius / 0.13
    out = []
    for point, normal in zip(p, n):
        occ, a = 0.0, 1.0
        for i in range(taps):
            h = (0.01 + 0.12 * i / (taps - 1)) * s
            occ += max(h - float(field((point + h * normal)[None])[0]), 0.0) * a / s
            a *= falloff
        out.append(min(max(1 - strength * occ, 0.0), 1.0))
    return np.array(out)


def test_early_stop_changes_nothing_but_work():
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-0.3, 0.3, 400), np.zeros(400), np.zeros(400)])
    # a ceiling whose height g = 0.01 .. 0.31 rises with x: low ones saturate early
    field = lambda q: np.minimum(q[:, 1], 0.01 + 0.5 * (q[:, 0] + 0.3) - q[:, 1])
    got = calc_ao(field, p, np.repeat(UP, 400, axis=0), 0.13)
    want = reference_calc_ao(field, p, np.repeat(UP, 400, axis=0), 0.13)
    assert np.array_equal(got.ao, want) or np.allclose(got.ao, want, atol=1e-12, rtol=0)
    assert got.stopped > 0 and got.evaluations < 400 * 5


def test_sky_term_and_up_axis():
    n = np.array([[0, 0, 1.0]])
    assert ao_of(lambda p: p[:, 2], normals=n, sky=True, up=(0, 1, 0)) == [0.5]
    assert ao_of(lambda p: p[:, 2], normals=n, sky=True, up=(0, 0, 1)) == [1.0]


# -- the same oracles on real triangle meshes, exact SDF and grid ------------

def floor_and_wall(x):
    floor = box_mesh((-2, -1, -2), (2, 0, 2))
    wall = box_mesh((x, -0.5, -2), (x + 1, 2, 2))
    return trimesh.util.concatenate([floor, wall])


@pytest.mark.parametrize("x", [0.03, 0.07, 0.12])
def test_mesh_wall_exact_sdf(x):
    mesh = floor_and_wall(x)
    field = ExactSdf(np.asarray(mesh.vertices, float), np.asarray(mesh.faces))
    occ = np.sum(np.maximum(H - x, 0) * A)
    # exact point-mesh distances in double precision: only rounding error remains
    assert ao_of(field) == pytest.approx([np.clip(1 - 3 * occ, 0, 1)], abs=1e-9)


@pytest.mark.parametrize("x", [0.03, 0.07, 0.12])
def test_mesh_wall_grid(x):
    mesh = floor_and_wall(x)
    exact = ExactSdf(np.asarray(mesh.vertices, float), np.asarray(mesh.faces))
    expected = ao_of(exact)
    errors = []
    for ratio in (1 / 4, 1 / 8, 1 / 16, 1 / 32):
        cell = ratio * 0.13
        grid = build_grid(exact, ORIGIN, UP, tap_heights(0.13, 5), cell)
        errors.append(abs(ao_of(grid)[0] - expected[0]))
    # Trilinear interpolation is exact where the field is linear (one plane
    # closest); error appears only in cells the wall/floor medial plane cuts,
    # where it is at most the field's kink over a cell: |d_interp - d| <= cell/2
    # per tap, hence |dAO| <= 3 * sum(0.95^i) * (cell/2) / s.
    bounds = [3 * A.sum() * (r * 0.13 / 2) / 1.0 for r in (1 / 4, 1 / 8, 1 / 16, 1 / 32)]
    assert all(e <= b + 1e-12 for e, b in zip(errors, bounds)), (errors, bounds)
    assert errors[-1] <= errors[0]


@pytest.mark.parametrize("k", [1e-4, 1e-2, 1.0, 1e3, 1e5])
def test_scale_invariance_exact(k):
    mesh = floor_and_wall(0.07)
    base = ExactSdf(np.asarray(mesh.vertices, float), np.asarray(mesh.faces))
    scaled = ExactSdf(np.asarray(mesh.vertices, float) * k, np.asarray(mesh.faces))
    a = ao_of(base)
    b = calc_ao(scaled, ORIGIN * k, UP, 0.13 * k).ao
    # relative double precision on distances ~1e-16 * scene size / R: far below 1e-9
    assert b == pytest.approx(a, abs=1e-9)


def test_translation_far_from_origin():
    offset = np.array([1e6, -1e6, 1e6])
    mesh = floor_and_wall(0.07)
    base = ExactSdf(np.asarray(mesh.vertices, float), np.asarray(mesh.faces))
    moved = ExactSdf(np.asarray(mesh.vertices, float) + offset, np.asarray(mesh.faces))
    a = ao_of(base)
    b = calc_ao(moved, ORIGIN + offset, UP, 0.13).ao
    # coordinates at 1e6 carry ~1e-10 absolute rounding in float64; AO moves by ~1e-9 at most
    assert b == pytest.approx(a, abs=1e-6)


def test_fused_grid_kernel_equals_the_generic_loop():
    """calcAO through an SdfGrid runs one compiled pass; it must equal, bit for bit, the per-tap loop
    over the grid's own ``__call__`` (the arithmetic of the tap keys), early stops and counts included."""
    from aobake.io.load import load_scene
    from aobake.sampling.vertices import vertex_samples
    from aobake.fields.grid import GridPair, sample_grid

    scene = load_scene(ASSETS / "spot" / "spot_triangulated.obj")
    s = vertex_samples(scene)
    radius = 0.1 * scene.diagonal
    exact = ExactSdf(scene.vertices, scene.faces)
    grid = sample_grid(exact, s.points, s.normals, radius)
    fused = calc_ao(grid, s.points, s.normals, radius, active=s.active)
    plain = calc_ao(lambda q: grid(q), s.points, s.normals, radius, active=s.active)
    assert np.array_equal(fused.ao, plain.ao)
    assert (fused.evaluations, fused.stopped) == (plain.evaluations, plain.stopped) and fused.stopped > 0
    # A GridPair: samples whose taps reach the extra grid's cells take the generic loop, same values.
    half = np.arange(len(s.points)) % 2 == 0
    main = sample_grid(exact, s.points[half], s.normals[half], radius)
    pair = GridPair(main, sample_grid(exact, s.points[~half], s.normals[~half], radius))
    both = calc_ao(pair, s.points, s.normals, radius, active=s.active)
    assert np.array_equal(both.ao, calc_ao(lambda q: pair(q), s.points, s.normals, radius, active=s.active).ao)
    with pytest.raises(ValueError, match="outside"):
        calc_ao(main, s.points, s.normals, radius)
