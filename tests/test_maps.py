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
from aobake.estimators.thickness import raytrace_thickness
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
    plan = SimpleNamespace(groups=[SimpleNamespace(width=4, height=4, texcoord=0)])
    assert ao_images(texels, np.zeros(0), plan, 2)[0].values.shape == (4, 4)
    assert ao_images(texels, np.zeros((0, 3)), plan, 2)[0].values.shape == (4, 4, 3)
