"""UDIM: UV sets whose charts sit in integer tiles, baked one image per tile.  The assets are made from shared
assets by tests/udim_assets.py (whole charts moved into other tiles), so a UDIM bake can be held texel for
texel against the same bake on the untiled layout."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import aobake
from aobake.io.image import encode_png
from aobake.sampling.udim import strip_uv, tile_name, tile_slices, triangle_tiles
from aobake.tools.cli import main
from conftest import ROOT, asset, blender, errors_of, read_image, validate
from udim_assets import charts_over_tiles, materials_in_tiles

STEP = 1 / 255


@pytest.fixture(scope="module")
def bottle(tmp_path_factory):
    """The water bottle's charts over tiles 1001, 1002 and 1011, and its untiled source."""
    source = asset("WaterBottle/PF_WaterBottle_MR.gltf")
    return charts_over_tiles(source, tmp_path_factory.mktemp("udim") / "bottle_udim.glb"), source


def test_tiles_of_triangles():
    unit = np.array([[[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]]])
    # u + 1: the next tile; glTF's v - 1 (v counts down the image): the row above, 1011
    assert triangle_tiles(np.concatenate([unit, unit + (1, 0), unit + (0, -1), unit + (9, -2)])).tolist() == \
        [1001, 1002, 1011, 1030]
    assert triangle_tiles(unit + (0.5, 0)) is None       # across a tile border: tiling UVs, not UDIM
    assert triangle_tiles(unit + (-1, 0)) is None        # left of u = 0
    assert triangle_tiles(unit + (10, 0)) is None        # right of u = 10
    assert triangle_tiles(unit + (0, 1)) is None         # below the first row (glTF v > 1)
    strip = strip_uv(np.concatenate([unit, unit + (1, -1)]), np.array([1001, 1012]), (1001, 1012))
    np.testing.assert_allclose(strip[1], (unit[0] + (1, 0)) / (2, 1))  # the second tile: the strip's right half
    assert tile_name("a", 1012, "mari") == "a.1012" and tile_name("a", 1012, "mudbox") == "a_u2_v2"


def test_a_udim_bake_matches_the_untiled_bake(bottle):
    """Each tile's texels hold the AO the untiled layout's hold at the same place.  Texels within reach of
    charts of two tiles are left out: the untiled image gives them to the nearer chart, each tile to its own
    (353 of 41,097 at 256^2).  The rest agree within one 8-bit step but for one texel in 10,000 (a seam's
    stitching, solved to a relative residual of 1e-3 over another set of seams: 2.2 steps measured)."""
    tiled, source = bottle
    a = aobake.compute_ao(source, texture=256).images[0]
    b = aobake.compute_ao(tiled, texture=256).images[0]
    assert b.tiles == (1001, 1002, 1011) and b.values.shape == (256, 3 * 256)
    tiles = [(udim, b.values[:, cols], b.covered[:, cols]) for udim, cols in tile_slices(b.values.shape[1], b.tiles)]
    count = sum(covered.astype(int) for _, _, covered in tiles)
    assert ((count > 0) == a.covered).all()  # the tiles together cover what the untiled image does
    assert (count > 1).sum() < 0.01 * a.covered.sum()
    diff = np.concatenate([np.abs(values - a.values)[covered & (count == 1)] for _, values, covered in tiles])
    assert (diff > STEP + 1e-6).mean() <= 1e-4 and diff.max() <= 3 * STEP
    means = []
    for udim, values, covered in tiles:  # padded tile by tile: beyond the padding, each tile holds its own mean
        found, counts = np.unique(values[~covered], return_counts=True)
        means.append(found[counts.argmax()])
        assert abs(means[-1] - values[covered].mean()) < 0.02, udim  # (the mean before the seams are stitched)
    assert len(set(means)) == len(means)


@pytest.mark.parametrize("pattern, names", [("mari", ["b.1001.png", "b.1002.png", "b.1011.png"]),
                                            ("mudbox", ["b_u1_v1.png", "b_u2_v1.png", "b_u1_v2.png"])])
def test_maps_alone_write_one_file_per_tile(bottle, tmp_path, pattern, names):
    tiled, _ = bottle
    result = CliRunner().invoke(main, ["bake", str(tiled), str(tmp_path / "b.png"), "--texture", "64",
                                       "--udim-pattern", pattern, "--existing-occlusion", "replace"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
    baked = aobake.compute_ao(tiled, texture=64).images[0]
    for name, (_, cols) in zip(names, tile_slices(baked.values.shape[1], baked.tiles)):
        pixels = read_image(tmp_path / name)[..., 0]
        assert pixels.shape == (64, 64)
        np.testing.assert_allclose(pixels, np.rint(baked.values[:, cols] * 255) / 255, atol=1e-6)


def test_a_gltf_output_refuses_a_material_over_several_tiles(bottle, tmp_path):
    tiled, _ = bottle
    out = tmp_path / "b.glb"
    result = CliRunner().invoke(main, ["bake", str(tiled), str(out), "--texture", "64"])
    assert result.exit_code == 1
    assert "UDIM tiles 1001, 1002, 1011" in result.output and "glTF has no UDIM" in result.output
    assert "b_ao.1001.png" in result.output and ".usda" in result.output
    assert not list(tmp_path.iterdir())
    # --pack-into packs one image: refused before the bake too
    image = tmp_path.parent / "mask.png"
    image.write_bytes(encode_png(np.ones((64, 64)), 8))
    result = CliRunner().invoke(main, ["bake", str(tiled), str(tmp_path / "b.png"), "--texture", "64",
                                       "--pack-into", str(image)])
    assert result.exit_code == 1 and "UDIM tiles" in result.output and not list(tmp_path.iterdir())


def test_materials_each_in_their_own_tile_bake_into_gltf(tmp_path):
    """Each material in one tile: a glTF keeps one image per material (its sampler repeats, so tile 1002
    reads as 1001 does), validator-clean, the same AO as the untiled source's."""
    source = asset("backfacePicking.glb")
    tiled = materials_in_tiles(source, tmp_path / "tiles.glb")
    info = json.loads(CliRunner().invoke(main, ["info", str(tiled), "--json"]).output)
    assert [g["tiles"] for g in info["texture_uv"]] == [[], [1002]]
    out = tmp_path / "out.glb"
    aobake.bake(tiled, out, texture=128)
    assert errors_of(validate(out)[0]) == set()
    a, b = aobake.compute_ao(source, texture=128), aobake.compute_ao(tiled, texture=128)
    for x, y in zip(a.images, b.images, strict=True):
        assert np.abs(x.values - y.values).max() <= STEP


def test_a_usd_layer_reads_the_tiles_through_udim(bottle, tmp_path):
    """A USD stage of the tiled bottle: the layer writes one file per tile and wires ``name.<UDIM>.png`` into
    the UsdPreviewSurface's occlusion (UsdUVTexture resolves the token tile by tile)."""
    pytest.importorskip("pxr")
    from pxr import Usd, UsdShade
    from usd_scenes import gltf_to_usd

    tiled, _ = bottle
    stage_in = gltf_to_usd(tiled, tmp_path / "bottle.usda")
    out = tmp_path / "baked.usda"
    report = aobake.bake(stage_in, out, texture=64)
    assert any("UDIM tiles 1001, 1002, 1011" in line for line in report.changes), report.changes
    stage = Usd.Stage.Open(str(out))
    files = set()
    for prim in stage.Traverse():
        if prim.GetTypeName() == "Shader" and UsdShade.Shader(prim).GetIdAttr().Get() == "UsdUVTexture" and \
                prim.GetName() == "aobake_occlusion":
            files.add(UsdShade.Shader(prim).GetInput("file").Get().path)
    assert files == {"./baked_ao.<UDIM>.png"}
    baked = aobake.compute_ao(stage_in, texture=64).images[0]
    for udim, cols in tile_slices(baked.values.shape[1], baked.tiles):
        pixels = read_image(tmp_path / f"baked_ao.{udim}.png")[..., 0]
        np.testing.assert_allclose(pixels, np.rint(baked.values[:, cols] * 255) / 255, atol=1e-6)


def test_the_blender_addon_loads_the_tiles_as_one_tiled_image(bottle, tmp_path):
    """The add-on bakes a UDIM model as maps alone and gives its material one tiled image of every tile (and
    the thickness map beside it, tiled alike), as Blender's own UDIM bakes are."""
    tiled, _ = bottle
    out = tmp_path / "addon.json"
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "9", "--python",
                          str(ROOT / "tests" / "blender" / "addon_udim.py"), "--", str(ROOT / "blender_addon"),
                          f"{sys.executable} {ROOT / 'cli.py'}", str(tiled), str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and out.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    found = json.loads(out.read_text())
    assert found["texture"] and found["materials"]
    for name, record in found["materials"].items():
        for node in ("aobake AO", "aobake thickness"):
            image = record[node]
            assert image and image["source"] == "TILED" and "<UDIM>" in image["file"], (name, node, image)
            assert image["tiles"] == [[1001, [64, 64]], [1002, [64, 64]], [1011, [64, 64]]], (name, node)


def test_seams_across_tiles_read_as_a_single_images_do(bottle):
    """A viewer's bilinear reads on both sides of every smooth UV seam, as ``tools.seams`` takes them: the
    tiled bottle's agree as well as the untiled one's (its charts moved apart add seams where two pieces
    touched in UV: 476 seam points become 636 at 512^2), within one 8-bit step at the 99th percentile and
    the worst point (measured at 512^2: p99 0.0087 untiled, 0.0077 tiled; worst 0.0103, 0.0104)."""
    from aobake.sampling.vertices import vertex_samples
    from aobake.tools.seams import seam_reads

    gaps = []
    for model in reversed(bottle):  # (the untiled source first)
        baked = aobake.compute_ao(model, texture=256, existing_occlusion="replace")
        seams = seam_reads(baked.scene, baked.plan, vertex_samples(baked.scene).normals)
        reads = seams.read(baked.images, baked.plan)
        gaps.append(np.abs(reads[:, 0] - reads[:, 1])[seams.smooth])
    (untiled, tiled) = gaps
    assert len(tiled) >= len(untiled) > 100
    assert np.percentile(tiled, 99) <= np.percentile(untiled, 99) + STEP and tiled.max() <= untiled.max() + STEP
