"""The maps beside AO (--maps bent-normal,thickness): closed-form oracles for the estimators, the AO left as
it was, nothing computed that was not asked for, and the files as glTF, engines and three.js read them."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
import trimesh

from aobake import compute_ao
from aobake.core.errors import SettingsError
from aobake.core.settings import BakeSettings
from aobake.estimators import cones as cones_module
from aobake.estimators import stage as stage_module
from aobake.estimators import thickness as thickness_module
from aobake.estimators.cones import cone_ao
from aobake.estimators.raytrace import raytrace_ao
from aobake.estimators.field_thickness import STEPS, field_thickness
from aobake.estimators.thickness import raytrace_thickness
from aobake.fields.exact import ExactSdf
from aobake.fields.grid import SdfGrid, build_grid, sample_grid
from aobake.fields.thickness import slack
from aobake.geometry.taps import thickness_directions, thickness_pattern, thickness_set, thickness_steps
from aobake.pipeline import bake
from aobake.sampling import tangents as tangents_module

from conftest import asset, box_mesh, read_image, validate

UP = np.array([[0.0, 1.0, 0.0]])
ORIGIN = np.zeros((1, 3))
MAPS = ("ao", "bent-normal", "thickness")


def angle(a, b) -> float:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def floor_and_wall(gap: float):
    """A floor (y < 0) and a tall wall from x = gap on, as triangles."""
    floor = box_mesh((-20, -1, -20), (20, 0, 20))
    wall = box_mesh((gap, -1, -20), (gap + 5, 30, 20))
    return trimesh.util.concatenate([floor, wall])


def open_direction_mean(gap: float, radius: float, n: int = 2001) -> np.ndarray:
    """The cosine-weighted mean open direction at the origin of the floor beside the wall: the projected
    disc (x, z) of cosine-weighted directions is uniform, and a direction is shut where its ray meets the
    wall within the radius, x >= gap / radius (y = sqrt(1 - x^2 - z^2)); quadrature over the disc."""
    x, z = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    inside = x * x + z * z < 1
    open_ = inside & (x < gap / radius)
    y = np.sqrt(np.clip(1 - x * x - z * z, 0, 1))
    return np.array([x[open_].mean(), y[open_].mean(), 0.0])


def test_corner_tilt_is_atan_two_over_pi():
    # the quadrature itself against the closed form at a corner (gap 0): E[x | x < 0] = -4 / (3 pi), E[y] = 2/3
    assert angle(open_direction_mean(0.0, 1.0), UP) == pytest.approx(np.degrees(np.arctan(2 / np.pi)), abs=0.05)


def test_open_plane_bent_normal_is_the_normal():
    assert np.allclose(cone_ao(lambda p: p[:, 1], ORIGIN, UP, 1.0, bent=True).bent, UP, atol=1e-12)
    floor = box_mesh((-20, -1, -20), (20, 0, 20))
    traced = raytrace_ao(np.asarray(floor.vertices), np.asarray(floor.faces), ORIGIN, UP, 1.0, 4096, bent=True)
    assert angle(traced.bent, UP) < 1.0


@pytest.mark.parametrize("gap", [0.05, 0.2, 0.5])
def test_floor_beside_a_wall_tilts_away_by_the_computed_angle(gap):
    radius = 1.0
    expected = open_direction_mean(gap, radius)
    mesh = floor_and_wall(gap)
    point = np.array([[0.0, 0.0, 0.0]])
    traced = raytrace_ao(np.asarray(mesh.vertices), np.asarray(mesh.faces), point, UP, radius, 16384, bent=True)
    assert angle(traced.bent, expected) < 1.0
    assert traced.bent[0, 0] < 0  # away from the wall
    field = lambda p: np.minimum(p[:, 1], gap - p[:, 0])  # noqa: E731  (the wall occupies x > gap)
    coned = cone_ao(field, point, UP, radius, cones=32, steps=8, bent=True)
    assert angle(coned.bent, expected) < 8.0
    assert coned.bent[0, 0] < 0


def test_shut_sample_falls_back_to_the_normal():
    inside = cone_ao(lambda p: np.full(len(p), -1.0), ORIGIN, UP, 1.0, bent=True)
    assert inside.ao[0] == 0 and np.allclose(inside.bent, UP)


def test_sphere_thickness_is_four_thirds_of_its_radius():
    sphere = trimesh.creation.icosphere(5, radius=1.0)
    p = np.asarray(sphere.vertices)[::97]
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    value = raytrace_thickness(np.asarray(sphere.vertices), np.asarray(sphere.faces), p, n, 2.5, 1024)
    assert value * 2.5 == pytest.approx(np.full(len(p), 4 / 3), rel=0.01)


@pytest.mark.parametrize("t, distance", [(0.3, 1.0), (0.3, 0.2), (0.1, 2.0)])
def test_slab_thickness_is_the_clamped_mean_chord(t, distance):
    # E[min(t / mu, D)] over the cosine lobe (density 2 mu on [0, 1]) = 2t - t^2 / D where t < D, else D
    expected = (2 * t - t * t / distance) / distance if t < distance else 1.0
    slab = box_mesh((-50, -t, -50), (50, 0, 50))
    value = raytrace_thickness(np.asarray(slab.vertices), np.asarray(slab.faces), ORIGIN, UP, distance, 4096)
    assert value[0] == pytest.approx(expected, abs=0.01)


def test_a_sheet_is_not_thick():
    sheet = trimesh.Trimesh([[-5, 0, -5], [5, 0, -5], [5, 0, 5], [-5, 0, 5]], [[0, 2, 1], [0, 3, 2]])
    assert raytrace_thickness(np.asarray(sheet.vertices), np.asarray(sheet.faces), ORIGIN, UP, 1.0, 256)[0] == 0


def field_both(mesh, points, normals, distance, directions, solid=None):
    """Field thickness at ``points`` through the grid over the AO grid's lattice (the bake's path) and through
    the exact SDF (the walk's numpy path), and the AO grid's cell."""
    exact = ExactSdf(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), solid, band=True)
    grid = sample_grid(exact, points, normals, distance)  # (an AO grid of radius D: cell D / 12)
    through = field_thickness(exact, grid, points, normals, distance, distance, 1 / 12, directions)[0]
    return through, field_thickness(exact, exact, points, normals, distance, distance, 1 / 12, directions)[0], grid.cell


def lobe_mean(directions, value):
    """The K directions' own quadrature of the cosine lobe: sum_k c_k value(cos theta_k)."""
    axes, weights = thickness_set(directions)
    return float(weights @ value(-axes[:, 2]))


@pytest.mark.parametrize("directions", [9, 32])
def test_field_sphere_thickness_is_four_thirds_of_its_radius(directions):
    r, distance = 1.0, 2.5
    sphere = trimesh.creation.icosphere(5, radius=r)
    p = np.asarray(sphere.vertices)[::97]
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    grid, exact, cell = field_both(sphere, p, n, distance, directions)
    chords = lobe_mean(directions, lambda cos: 2 * r * cos) / distance  # the chords along the K directions
    assert chords == pytest.approx(4 * r / 3 / distance, abs=0.002)  # the Fibonacci set's quadrature of 2/3
    # The exit between reads s = D / 5 apart is where d, interpolated linearly, is 0: inside a sphere d is
    # convex along a chord (d'' <= 1 / r), so that root falls short by at most s^2 / (8 r) in d, over the
    # chord's slope cos(theta) at the exit; the grid's trilinear reads err by 3 c^2 / (8 r) more.
    s = distance / STEPS
    walk = lobe_mean(directions, lambda cos: s * s / (8 * r * cos)) / distance
    reads = lobe_mean(directions, lambda cos: 3 * cell * cell / (8 * r * cos)) / distance
    assert np.abs(exact - chords).max() <= walk
    assert np.abs(grid - chords).max() <= walk + reads
    assert (exact <= chords + 1e-9).all()  # (short, never long: the secant of a convex d)


@pytest.mark.parametrize("t, distance", [(0.3, 1.0), (0.3, 0.2), (0.1, 2.0), (0.05, 1.0)])
@pytest.mark.parametrize("directions", [9, 32])
def test_field_slab_thickness_is_the_clamped_mean_chord(t, distance, directions):
    expected = (2 * t - t * t / distance) / distance if t < distance else 1.0
    slab = box_mesh((-50, -t, -50), (50, 0, 50))
    grid, exact, _ = field_both(slab, ORIGIN, UP, distance, directions)
    chords = lobe_mean(directions, lambda cos: np.minimum(t / cos, distance)) / distance
    # a plane's field is linear, so the grid reads it exactly and the interpolated exit is exact, as is the
    # first read's "wall parallel to the surface" (t < D / 5): the K directions' own quadrature, to the
    # distance search's float32 (fcpw's, on coordinates of 50: ~1e-8 of D here)
    assert grid[0] == pytest.approx(chords, abs=1e-6) and exact[0] == pytest.approx(chords, abs=1e-6)
    # and that quadrature against the closed form: the midpoint rule in cos^2(theta) of min(t / cos, D),
    # whose kink and t / cos growth it under-reads (at t / D = 0.05 with 9 directions: 0.090 for 0.0975)
    assert chords == pytest.approx(expected, abs=0.008 if directions == 9 else 0.003)


def test_field_sheet_is_not_thick():
    sheet = trimesh.Trimesh([[-5, 0, -5], [5, 0, -5], [5, 0, 5], [-5, 0, 5]], [[0, 2, 1], [0, 3, 2]])
    for solid in (None, np.zeros((0, 3), np.int64)):  # signed by its winding number (1/2: outside), or unsigned
        grid, exact, _ = field_both(sheet, ORIGIN, UP, 1.0, 9, solid)
        assert grid[0] == 0 and exact[0] == 0  # behind it d = t cos(theta): a wall of no thickness


def test_field_leaves_through_an_opening_as_rays_escape():
    """A sphere with its top cap cut off (a hole 0.87 r across): from the bottom, the directions up through the
    hole leave where the winding number crosses 1/2, no surface there; the field counts them 0, as the rays
    that escape count 0, and reads far less than the closed sphere's 4r/3."""
    sphere = trimesh.creation.icosphere(5, radius=1.0)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    cup = trimesh.Trimesh(v, f[v[f].mean(axis=1)[:, 2] < 0.5], process=False)
    p = v[v[:, 2] < -0.9]
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    grid, exact, _ = field_both(cup, p, n, 2.5, 32)
    rays = raytrace_thickness(v, np.asarray(cup.faces), p, n, 2.5, 1024).mean()
    closed = 4 / 3 / 2.5
    # measured: rays 0.349, exact 0.394, grid 0.421 (the closed sphere 0.533): near the rim |d| is too small
    # for the bracket to break, and those directions count the way to the winding number's 1/2 crossing
    assert abs(exact.mean() - rays) < 0.3 * (closed - rays) and abs(grid.mean() - rays) < 0.45 * (closed - rays)


def test_field_thickness_takes_the_ao_grids_values_where_its_nodes_are_the_same():
    from aobake.fields import grid as grid_module
    from aobake.fields.thickness import thickness_field

    sphere = trimesh.creation.icosphere(4, radius=1.0)
    p = np.asarray(sphere.vertices)
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    exact = ExactSdf(p, np.asarray(sphere.faces), band=True)
    ao = sample_grid(exact, p, n, 0.5)
    taken = []
    known_values = grid_module.known_values

    def spy(*args):
        values = known_values(*args)
        taken.append(~np.isnan(values))  # (the caller fills the NaNs in place)
        return values
    grid_module.known_values = spy
    try:
        on = thickness_field(exact, ao, p, n, 0.35, 0.5, 1 / 12, 9, STEPS)  # (D < R: a box of its own)
    finally:
        grid_module.known_values = known_values
    alone = build_grid(exact, p, thickness_pattern(n, 0.35, 9, STEPS), thickness_steps(0.35, STEPS), ao.cell,
                       limit=on.cell * 2 + 0.35 / STEPS)
    assert 0.05 < taken[0].mean() < 0.9  # (some nodes the AO grid had, round the surface; most it had not)
    dirs = thickness_directions(n, 9)
    probe = np.concatenate([p + h * dirs[k] for k in range(9) for h in thickness_steps(0.35, STEPS)])
    near = np.abs(exact(probe)) < 0.35 / STEPS  # (values are exact within a spacing and two cells, clamped beyond)
    assert near.mean() > 0.3 and np.abs(on(probe) - exact(probe))[near].max() < 0.05 * ao.cell  # (no shift)
    assert np.abs(on(probe) - alone(probe)).max() < 1e-12  # the AO's values are the exact SDF's, as its own


def test_the_field_walk_and_its_kernel_are_one_rule(monkeypatch):
    """The grid kernel (``_march``) and the numpy walk (``_walk``: exact fields, small grids) on the same
    reads: the grid read as a field by numpy (``SdfGrid.__call__``: the kernel's trilinear bits)."""
    import aobake.estimators.field_thickness as ft

    monkeypatch.setattr(ft, "use_kernel", lambda rows: True)  # (the kernel, however few the taps)

    mesh = asset("spot/spot_triangulated.obj")
    scene = compute_ao(mesh, vertex_fit="point").scene
    exact = ExactSdf(scene.vertices, scene.faces, band=True)
    from aobake.sampling.vertices import vertex_samples

    samples = vertex_samples(scene)
    p, n = samples.points[samples.active][::7], samples.normals[samples.active][::7]
    ao = sample_grid(exact, p, n, 0.3)
    kernel, inside = field_thickness(exact, ao, p, n, 0.3, 0.3, 1 / 12, 16)
    assert isinstance(inside, SdfGrid) and inside is not ao
    dirs = thickness_directions(n, 16)
    t = thickness_steps(0.3, STEPS)
    axes, weights = thickness_set(16)
    reads = np.stack([np.stack([inside(p + h * dirs[k]) for h in t]) for k in range(16)])
    walked = weights @ np.minimum(ft._walk(reads, t, -axes[:, 2], slack(inside, 0.3)), 0.3) / 0.3
    assert np.abs(walked - kernel).max() < 1e-12 and kernel.std() > 0.05


def test_field_thickness_agrees_with_the_rays_on_spot():
    """Per vertex, field thickness (32 directions) against the ray version (64 rays) and the 1024-ray
    reference: measured on spot (benchmarks/maps.py) 0.009 from the reference in the mean (the rays' 64:
    0.009), 0.002 in bias; the bounds leave room for the reference's own noise."""
    def thickness(**how):
        return compute_ao(asset("spot/spot_triangulated.obj"), maps=("ao", "thickness"), vertex_fit="point",
                          **how).vertex_thickness
    field, rays = thickness(), thickness(thickness_method="rays")
    reference = thickness(method="raytrace", rays=1024)
    assert np.abs(field - reference).mean() < 0.012 and abs((field - reference).mean()) < 0.005
    assert np.abs(field - rays).mean() < 0.016
    assert np.abs(rays - reference).mean() < 0.012  # (the reference is the rays': a check of the check)


def test_hidden_samples_get_ray_traced_thickness(tmp_path, monkeypatch):
    """A box sunk half into a larger one: its vertices inside the larger box are hidden from the field (ray
    traced for their AO), and their thickness is the rays' too, the others' the field's."""
    big, small = box_mesh((-1, -1, -1), (1, 1, 1)), box_mesh((0.5, 0.5, 0.5), (1.5, 1.5, 1.5))
    path = tmp_path / "sunk.obj"
    trimesh.util.concatenate([big, small]).export(path)
    traced = []
    real = thickness_module.raytrace_thickness
    monkeypatch.setattr(thickness_module, "raytrace_thickness",
                        lambda *args, **kwargs: traced.append((args[2], real(*args, **kwargs))) or traced[-1][1])
    baked = compute_ao(path, maps=("ao", "thickness"), vertex_fit="point", radius=0.5, thickness_method="field")
    assert baked.report.counts["hidden_samples_ray_traced"] > 0 and len(traced) == 1
    points, values = traced[0]
    assert len(points) == baked.report.counts["hidden_samples_ray_traced"]
    in_big, in_small = (np.abs(points) < 1).all(axis=1), ((points > 0.5) & (points < 1.5)).all(axis=1)
    assert (in_big | in_small).all() and in_big.any() and in_small.any()  # (each box's corner in the other)
    at = [int(np.flatnonzero((baked.scene.vertices == q).all(axis=1))[0]) for q in points]
    assert np.array_equal(baked.vertex_thickness[at], values)


def test_auto_thickness_reads_the_field_on_one_closed_solid_and_rays_elsewhere(tmp_path, monkeypatch):
    """auto: the field on a closed solid (spot, split at its UV seams, is one once welded), rays on two
    interpenetrating boxes (the field's inside is their union) and on an open mesh (the teapot)."""
    big, small = box_mesh((-1, -1, -1), (1, 1, 1)), box_mesh((0.5, 0.5, 0.5), (1.5, 1.5, 1.5))
    sunk = tmp_path / "sunk.obj"
    trimesh.util.concatenate([big, small]).export(sunk)
    read = []
    real = thickness_module.field_thickness
    monkeypatch.setattr(thickness_module, "field_thickness", lambda *a, **k: read.append(1) or real(*a, **k))
    for path, field in [(asset("spot/spot_triangulated.obj"), True), (sunk, False), (asset("teapot.obj"), False)]:
        read.clear()
        baked = compute_ao(path, maps=("ao", "thickness"), vertex_fit="point")
        assert bool(read) == field, path
        assert baked.vertex_thickness is not None and np.isfinite(baked.vertex_thickness).all()


def test_thickness_method_is_checked():
    with pytest.raises(SettingsError, match="--thickness-method shapes"):
        BakeSettings(thickness_method="field")
    with pytest.raises(SettingsError, match="--method raytrace does not build"):
        BakeSettings(thickness_method="field", method="raytrace", maps="ao,thickness")
    with pytest.raises(SettingsError, match="thickness_method"):
        BakeSettings(thickness_method="cones", maps="ao,thickness")


@pytest.mark.parametrize("method", ["auto", "cones", "raytrace"])
def test_ao_is_unchanged_by_the_maps(method):
    extra = {"rays": 16} if method == "raytrace" else {}
    plain = compute_ao(asset("Duck.glb"), method=method, texture=64, **extra)
    both = compute_ao(asset("Duck.glb"), method=method, texture=64, maps=MAPS, **extra)
    assert all(np.array_equal(a.values, b.values) for a, b in zip(plain.images, both.images))
    assert set(both.maps) == {"bent-normal", "thickness"} and plain.maps == {}
    vertex = compute_ao(asset("Duck.glb"), method=method, maps=MAPS, vertex_fit="point", **extra)
    assert np.array_equal(vertex.vertex_ao, compute_ao(asset("Duck.glb"), method=method, vertex_fit="point",
                                                       **extra).vertex_ao)
    assert vertex.vertex_bent.shape == (len(vertex.scene.vertices), 3) and vertex.vertex_thickness is not None


def test_ao_alone_computes_no_map(monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("computed a map that was not asked for")

    for module, name in ((cones_module, "bent_normals"), (stage_module, "bake_thickness"),
                         (thickness_module, "field_thickness"), (thickness_module, "raytrace_thickness"),
                         (stage_module, "_cone_field"), (tangents_module, "corner_tangents")):
        monkeypatch.setattr(module, name, never)
    for method in ("auto", "cones"):
        baked = compute_ao(asset("Duck.glb"), method=method, texture=64)
        assert baked.maps == {}
    with pytest.raises(AssertionError, match="not asked"):  # (the spies are where the maps are made)
        compute_ao(asset("Duck.glb"), method="cones", texture=64, maps=("ao", "bent-normal"))
    for how in ({"method": "auto"}, {"method": "auto", "thickness_method": "rays"}):
        with pytest.raises(AssertionError, match="not asked"):
            compute_ao(asset("Duck.glb"), texture=64, maps=("ao", "thickness"), **how)


def test_bad_maps_are_refused():
    with pytest.raises(SettingsError, match="'normals' is not a map"):
        BakeSettings(maps="ao,normals")
    with pytest.raises(SettingsError, match="--normal-format"):
        BakeSettings(normal_format="directx")
    with pytest.raises(SettingsError, match="--thickness-distance"):
        BakeSettings(thickness_distance=1.0)
    assert BakeSettings(maps="thickness,bent_normal").maps == MAPS[:1] + ("bent-normal", "thickness")


def test_directx_flips_green_only(tmp_path):
    images = {}
    for fmt in ("opengl", "directx"):
        bake(asset("spot/spot_triangulated.obj"), tmp_path / f"{fmt}.png", texture=64, maps=MAPS[:2],
             normal_format=fmt, up="+y")
        images[fmt] = np.rint(read_image(tmp_path / f"{fmt}_bent.png") * 255).astype(int)
    gl, dx = images["opengl"], images["directx"]
    assert np.array_equal(gl[..., [0, 2]], dx[..., [0, 2]])
    assert np.abs(gl[..., 1] + dx[..., 1] - 255).max() <= 1
    assert np.abs(gl[..., 1] - dx[..., 1]).max() > 20  # (not a flat map)


def test_glb_with_maps_is_valid_and_wired(tmp_path):
    out = tmp_path / "duck.glb"
    bake(asset("Duck.glb"), out, texture=64, maps=MAPS)
    report = validate(out)[0]
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]
    gltf = pygltflib.GLTF2().load(str(out))
    assert "KHR_materials_volume" in gltf.extensionsUsed
    wired = [m for m in gltf.materials if m.extensions and "KHR_materials_volume" in m.extensions]
    assert wired
    for material in wired:
        volume = material.extensions["KHR_materials_volume"]
        radius = 0.1 * compute_ao(asset("Duck.glb"), texture=64).scene.diagonal
        assert volume["thicknessFactor"] == pytest.approx(radius / 0.01)  # the Duck's node scales by 0.01
        bent = material.extras["aobake"]["bentNormal"]
        assert (tmp_path / bent["uri"]).is_file() and bent["space"] == "opengl"
        assert material.normalTexture is None  # a bent normal is not a shading normal


def test_vertex_attributes(tmp_path):
    out = tmp_path / "duck.glb"
    bake(asset("Duck.glb"), out, maps=MAPS)
    assert validate(out)[0]["issues"]["numErrors"] == 0
    gltf = pygltflib.GLTF2().load(str(out))
    attrs = gltf.meshes[0].primitives[0].attributes
    assert gltf.accessors[attrs._BENT_NORMAL].type == "VEC3" and gltf.accessors[attrs._THICKNESS].type == "SCALAR"
    with pytest.raises(SettingsError, match="glTF vertex attributes"):
        bake(asset("Duck.glb"), tmp_path / "duck.ply", maps=MAPS)
    assert not (tmp_path / "duck.ply").exists()


def test_exr_bakes_write_float_maps_beside_the_gltf(tmp_path):
    bake(asset("spot/spot_triangulated.obj"), tmp_path / "spot.gltf", texture=32, maps=MAPS, image_format="exr")
    names = {p.name for p in tmp_path.iterdir()}
    assert {"spot_ao.exr", "spot_bent.exr", "spot_thickness.exr", "spot_bent.png", "spot_thickness.png"} <= names


def test_maps_alone_beside_the_ao_map(tmp_path):
    out = tmp_path / "spot.exr"
    bake(asset("spot/spot_triangulated.obj"), out, texture=32, maps=MAPS, image_format="exr")
    assert {p.name for p in tmp_path.iterdir()} == {"spot.exr", "spot_bent.exr", "spot_thickness.exr"}


def test_three_js_reads_the_thickness_map(tmp_path):
    from test_web_viewer import view

    out = tmp_path / "duck.glb"
    bake(asset("Duck.glb"), out, texture=64, maps=("ao", "thickness"))
    found = view(out)
    assert found["info"] and all(m["physical"] and m["thicknessMap"] and m["aoMap"] for m in found["info"])
    volume = pygltflib.GLTF2().load(str(out)).materials[0].extensions["KHR_materials_volume"]
    assert all(m["thickness"] == pytest.approx(volume["thicknessFactor"]) for m in found["info"])
    assert all(m["thicknessChannel"] == m["aoChannel"] for m in found["info"])


@pytest.mark.parametrize("method", ["cones", "raytrace"])
def test_high_to_low_bent_normals_lean_out_of_the_groove_in_the_low_frame(tmp_path, method):
    """The bent normal at the projected high-poly point, in the low quad's tangent frame (+u = +x, up the
    image = +y): in the groove it leans away from the nearer wall (R above 1/2 by the left wall, below by
    the right), along y (hardly) at all."""
    from test_high_to_low import GROOVE, grooved_slab, low_plane

    high, low = grooved_slab(tmp_path / "high.obj"), low_plane(tmp_path / "low.glb")
    size = 32
    baked = compute_ao(low, high=high, texture=size, uv="existing", radius=0.3, method=method, ray_back=0.5,
                       ray_front=0.1, padding=0, maps=("ao", "bent-normal"), **({"rays": 1024} if method == "raytrace"
                                                                                else {}))
    bent = baked.maps["bent-normal"][0].values
    x = ((np.arange(size) + 0.5) / size * 2 - 1) * 0.6  # texel columns' x
    left = np.flatnonzero((x > GROOVE[0]) & (x < GROOVE[0] + 0.06))
    right = np.flatnonzero((x < GROOVE[1]) & (x > GROOVE[1] - 0.06))
    rows = slice(4, size - 4)
    assert (bent[rows][:, left, 0] > 0.6).all() and (bent[rows][:, right, 0] < 0.4).all()
    # along y: the rays' symmetric; the 9 cones' golden-angle azimuths are not mirror-symmetric (up to 7 deg)
    assert np.abs(bent[rows, :, 1] - 0.5).max() < (0.08 if method == "cones" else 0.03)


def test_blender_reads_the_bent_normal_map_as_a_tangent_space_normal_map(tmp_path):
    from test_viewers import blender_import

    out = tmp_path / "duck.gltf"
    bake(asset("Duck.glb"), out, texture=64, maps=("ao", "bent-normal"))
    materials = blender_import(out, tmp_path)["bent_maps"]
    assert materials, "no material named its bent normal map in extras Blender kept"
    for found in materials.values():
        assert found["has_data"] and found["size"] == [64, 64] and found["channels"] >= 3
        assert found["normal_map_space"] == "TANGENT" and found["linked"] and found["valid_links"]
        assert found["uv_map"] and found["uv_map"] in found["uv_maps"] and found["space"] == "opengl"


def test_preview_shows_each_map(tmp_path):
    from aobake.tools.preview import preview

    out = tmp_path / "duck.glb"
    bake(asset("Duck.glb"), out, texture=64, maps=MAPS)
    vertex = tmp_path / "duck_v.glb"
    bake(asset("Duck.glb"), vertex, maps=MAPS)
    sheets = {}
    for path in (out, vertex):
        for name in ("ao", "bent-normal", "thickness"):
            sheet = tmp_path / f"{path.stem}_{name}.png"
            preview(path, sheet, views=("front",), size=96, map=name)
            sheets[path.stem, name] = read_image(sheet)[..., :3]
    for stem in ("duck", "duck_v"):
        bent, ao = sheets[stem, "bent-normal"], sheets[stem, "ao"]
        panel = slice(0, 96 + 40)  # the first panel's columns (and its label)
        blue = (bent[:, panel, 2] > 0.8) & (bent[:, panel, 0] < 0.8)  # a normal map's flat blue
        assert blue.sum() > 500 and not np.array_equal(bent[:, panel], ao[:, panel])
    with pytest.raises(SettingsError, match="no thickness map"):
        preview(asset("Duck.glb"), tmp_path / "plain.png", views=("front",), size=64, map="thickness")


@pytest.mark.parametrize("thickness", ["field", "rays"])
def test_a_two_sided_sheet_keeps_its_fronts_maps_and_no_thickness(thickness):
    baked = compute_ao(asset("alligator.obj"), maps=MAPS, two_sided="on", vertex_fit="point", up="+z",
                       thickness_method=thickness)
    used = baked.scene.used
    assert baked.report.counts["two_sided_samples"] > 0
    # a lone sheet bounds no inside: every ray escapes (0); the field behind it reads t cos(theta), a wall of
    # no thickness (0 to rounding: t - d / cos(theta) at coordinates of 1000, 1e-8 of D)
    assert np.abs(baked.vertex_thickness[used]).max() < 1e-6
    from aobake.sampling.vertices import vertex_samples

    normals = vertex_samples(baked.scene).normals[used]
    front = np.einsum("ni,ni->n", baked.vertex_bent[used], normals)
    assert (front > 0.99).mean() > 0.99  # a flat sheet alone, open all round: its front's normal


def test_images_of_no_samples_one_or_three_channels():
    from types import SimpleNamespace

    from aobake.sampling.texels import TexelSamples, ao_images
    from aobake.sampling.vertices import Samples

    none = np.zeros(0, np.int64)
    texels = TexelSamples(Samples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool)), none, none.copy(),
                          np.zeros(0))
    plan = SimpleNamespace(groups=[SimpleNamespace(width=4, height=4, texcoord=0, tiles=())])
    assert ao_images(texels, np.zeros(0), plan, 2)[0].values.shape == (4, 4)
    assert ao_images(texels, np.zeros((0, 3)), plan, 2)[0].values.shape == (4, 4, 3)
