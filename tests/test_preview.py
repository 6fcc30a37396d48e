"""Preview renders: pixel values of scenes with known AO, every output encoding, --compare, every glTF asset."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from aobake.pipeline import bake
from aobake.tools.preview import SKY_COLOR, linear_to_srgb, panels, preview, read_look, render
from aobake.core.settings import DEFAULTS

from conftest import GLTF_FILES, asset, read_image, write_gltf
from test_texture import A, H, floor_and_wall_scene

pytest.importorskip("embreex")
R = 0.13
WEST = (-90.0, 60.0)  # from the floor's side of the wall, looking down


def floor_ao(gap):
    """calcAO's closed form on a floor at horizontal distance ``gap`` from a wall (exact SDF)."""
    occ = (np.maximum(H[None, :] - np.asarray(gap)[:, None], 0) * A).sum(axis=1)
    return np.clip(1 - 3 * occ, 0, 1)


def floor_pixels(frame, w=0.25, margin=0.01):
    """Pixels that see the floor top away from its edges, and their horizontal gap to the wall."""
    p = frame.position
    on = frame.hit & (np.abs(p[..., 1]) < 1e-4) & (p[..., 0] > -w + margin) & (p[..., 0] < -margin) \
        & (np.abs(p[..., 2]) < 0.5 - margin)
    return on, -p[..., 0][on]


def test_texture_bake_renders_the_closed_form(tmp_path):
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    out = tmp_path / "fw_ao.glb"
    bake(src, out, DEFAULTS.replace(texture=256, radius=R, method="exact", bit_depth=16))
    frame = render(read_look(out), WEST, 384)
    on, gap = floor_pixels(frame)
    assert on.sum() > 800
    err = np.abs(frame.ao[on] - floor_ao(gap))
    # bilinear reads of the texels of a piecewise-linear AO: a fraction of a texel's slope at the kinks
    assert err.mean() < 1e-3 and err.max() < 0.01, (err.mean(), err.max())


@pytest.mark.parametrize("encoding", ["color", "uv", "attribute"])
def test_every_vertex_encoding_renders_the_baked_values(tmp_path, encoding):
    """The floor top is one quad: a viewer interpolates its 4 vertex values linearly in x."""
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    out = tmp_path / f"fw_{encoding}.glb"
    # (calcAO's own value at the wall's foot: the ray tracer's there would be 0.5, estimators.stage)
    bake(src, out, DEFAULTS.replace(radius=R, method="exact", encoding=encoding, hidden_rays=0))
    look = read_look(out)
    assert look.sources()[0] == {"color": "COLOR_0", "uv": "occlusionTexture", "attribute": "_OCCLUSION"}[encoding]
    frame = render(look, WEST, 192)
    on, gap = floor_pixels(frame)
    at_wall, far = floor_ao(np.array([0.0]))[0], 1.0  # vertex values at x = 0 and x = -0.25 (> R away)
    expected = at_wall + (far - at_wall) * gap / 0.25
    tolerance = 1.5 / 255 if encoding == "uv" else 1e-4  # the ramp is an 8-bit image
    assert np.abs(frame.ao[on] - expected).max() < tolerance


def test_lit_panels_are_what_the_lights_give(tmp_path):
    """A lone plane facing up: AO 1; the sky panel is the sky colour times the albedo, sRGB-encoded."""
    v = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], float)
    src = write_gltf(tmp_path / "plane.glb", [dict(vertices=v, faces=np.array([[0, 2, 1], [0, 3, 2]]),
                                                   normals=np.tile([0, 1, 0], (4, 1)))])
    out = tmp_path / "plane_ao.glb"
    bake(src, out, DEFAULTS)
    frame = render(read_look(out), "top", 64)
    ao_panel, sky, sky_ao, back, back_ao = panels(frame)
    hit = frame.hit
    assert hit.sum() > 1000
    assert np.abs(ao_panel[hit] - 1.0).max() < 1e-6  # barycentrics from Embree are float32
    expected = linear_to_srgb(SKY_COLOR)  # glTF's default material: white; n = up: full sky
    assert np.abs(sky[hit] - expected).max() < 1e-6 and np.abs(sky_ao[hit] - expected).max() < 1e-6
    assert np.all(back[hit] == 0.0)  # the back light is horizontal: a floor gets none


def test_png_pixels_are_the_panels(tmp_path):
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    out = tmp_path / "fw_ao.glb"
    bake(src, out, DEFAULTS.replace(radius=R, method="exact"))
    png = tmp_path / "p.png"
    stats = preview(out, png, views=["top"], size=128)
    assert stats["ao_sources"] == ["COLOR_0"]
    sheet = read_image(png)
    frame = render(read_look(out), "top", 128)
    ao_panel = panels(frame)[0]
    # find the AO panel in the sheet: the first 128 x 128 block below the title and label rows
    h, w = sheet.shape[:2]
    assert w >= 5 * 128 and h >= 128
    found = False
    for y in range(0, h - 128):
        block = sheet[y:y + 128, 4:4 + 128, :3]
        if np.abs(block - np.round(ao_panel * 255) / 255).max() < 1e-6:
            found = True
            break
    assert found, "the AO panel must appear unchanged in the sheet"


def test_compare_with_itself_and_with_another_bake(tmp_path):
    spot = asset("spot/spot_triangulated.obj")
    vertex, texture = tmp_path / "v.glb", tmp_path / "t.glb"
    bake(spot, vertex, DEFAULTS)
    bake(spot, texture, DEFAULTS.replace(texture=512))
    same = preview(vertex, tmp_path / "same.png", views=["front"], size=128, compare=vertex)
    assert same["mean_abs_difference"] == 0.0
    other = preview(texture, tmp_path / "other.png", views=["front", "side"], size=128, compare=vertex)
    assert 0 < other["mean_abs_difference"] < 4 / 255, other


def test_preview_cli_and_bake_preview(tmp_path):
    out, png = tmp_path / "duck.glb", tmp_path / "duck.png"
    run = subprocess.run([sys.executable, "-m", "aobake", "bake", str(asset("Duck.glb")), str(out),
                          "--preview", str(png)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert read_image(png).shape[1] == 5 * 512 + 6 * 8
    run = subprocess.run([sys.executable, "-m", "aobake", "preview", str(out), "-o", str(tmp_path / "c.png"),
                          "--compare", str(asset("Duck.glb")), "--size", "96", "--views", "front", "--json"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["mean_abs_difference"] > 0  # the input has no AO: all white
    bad = subprocess.run([sys.executable, "-m", "aobake", "preview", str(tmp_path / "missing.glb"), "-o",
                          str(tmp_path / "m.png")], capture_output=True, text=True)
    assert bad.returncode == 3 and "missing.glb" in bad.stderr and not (tmp_path / "m.png").exists()
    bad = subprocess.run([sys.executable, "-m", "aobake", "preview", str(out), "-o", str(tmp_path / "m.jpg")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "PNG" in bad.stderr


@pytest.mark.parametrize("name", GLTF_FILES)
def test_preview_of_every_gltf_asset(tmp_path, name):
    stats = preview(asset(name), tmp_path / "p.png", views=["front", "top"], size=96)
    assert read_image(tmp_path / "p.png").shape[0] > 2 * 96
    assert stats["ao_sources"]


def test_ply_output_is_read_at_its_float_precision(tmp_path):
    """aobake's PLY holds 8-bit colours and a float `ao` property: the preview reads the float, per part."""
    import trimesh

    out = tmp_path / "spot.ply"
    bake(asset("spot/spot_triangulated.obj"), out, DEFAULTS)
    look = read_look(out)
    raw = trimesh.load(out, process=False).metadata["_ply_raw"]["vertex"]["data"]["ao"]
    assert look.sources() == ["COLOR_0"]
    assert np.array_equal(look.parts[0].vertex_ao, np.asarray(raw, np.float64))
