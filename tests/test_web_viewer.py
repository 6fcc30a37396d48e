"""Every output kind in a web viewer: three.js's GLTFLoader in a real headless Chromium (software WebGL),
tools/viewer/check.mjs.  What the user would see: the occlusion map on ``aoMap`` with the right UV channel,
COLOR_0 as vertex colours, and rendered pixels that differ with AO on and off exactly where AO < 1."""

from __future__ import annotations

import base64
import json
import subprocess

import numpy as np
import pytest

from aobake.core.settings import DEFAULTS
from aobake.pipeline import bake

from conftest import ROOT, VIEWER, asset, ensure_viewer, node_for

SAMPLE = ROOT / "samples" / "blocks.glb"


def view(path) -> dict:
    node = node_for(ensure_viewer(), "the web viewer check")
    out = path.with_suffix(".viewer.json")
    run = subprocess.run([node, str(VIEWER / "check.mjs"), str(path), str(out)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0 and out.is_file(), run.stdout[-2000:] + run.stderr[-2000:]
    found = json.loads(out.read_text())
    assert found["errors"] == [], found["errors"]
    size = found["size"]
    for key in ("on", "off", "ao"):  # (rows bottom-up, as WebGL reads them)
        found[key] = np.frombuffer(base64.b64decode(found[key]), np.uint8).reshape(size, size, 4)[..., :3]
    return found


def assert_ao_shows_where_it_is(found) -> None:
    """AO on and off differ where the AO pass is below 1, and only there."""
    model = found["off"].astype(int).sum(axis=2) > 0  # the background is black in both lit renders
    ao = found["ao"][..., 0].astype(int)
    diff = np.abs(found["on"].astype(int) - found["off"].astype(int)).sum(axis=2)
    dark, clear = model & (ao < 200), model & (ao >= 254)
    assert dark.sum() > 50, "no occluded pixel in view"
    assert (diff[dark] > 3).mean() > 0.9  # occluded: AO changes what is seen
    assert (diff[clear] <= 3).mean() > 0.99  # unoccluded: nothing changes


def test_vertex_colours_show_as_ao(tmp_path):
    out = tmp_path / "v.glb"
    bake(SAMPLE, out, DEFAULTS)
    found = view(out)
    assert found["info"] and all(m["color"] and m["vertexColors"] and not m["aoMap"] for m in found["info"])
    assert all(m["metalness"] == 0 for m in found["info"])  # the plain dielectric: AO is visible, not black
    assert_ao_shows_where_it_is(found)


def test_the_uv_encodings_ramp_is_the_ao_map(tmp_path):
    out = tmp_path / "u.glb"
    bake(SAMPLE, out, DEFAULTS.replace(encoding="uv"))
    found = view(out)
    for mesh in found["info"]:  # the samples have no UVs: the spare set is TEXCOORD_0, three.js's "uv"
        assert mesh["aoMap"] and mesh["aoChannel"] == 0 and mesh["uvSets"] == ["uv"]
    assert_ao_shows_where_it_is(found)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_a_generated_atlas_is_the_ao_map(tmp_path, suffix):
    out = tmp_path / f"t{suffix}"
    bake(SAMPLE, out, DEFAULTS.replace(texture=256))
    found = view(out)
    assert all(m["aoMap"] and m["aoChannel"] == 0 for m in found["info"])
    assert_ao_shows_where_it_is(found)


def test_a_map_on_the_next_free_set(tmp_path):
    """The truck's TEXCOORD_0 can't carry a bake: the map goes on the next free set of each primitive (three.js's
    uv1 for the body and wheels, which have a TEXCOORD_0; uv for the glass and trim, which had none)."""
    out = tmp_path / "truck.glb"
    bake(asset("CesiumMilkTruck.glb"), out, DEFAULTS.replace(texture=256))
    found = view(out)
    for mesh in found["info"]:
        assert mesh["aoMap"] and mesh["aoChannel"] == len(mesh["uvSets"]) - 1
    assert sum(m["aoChannel"] == 1 for m in found["info"]) >= 3
    assert_ao_shows_where_it_is(found)


def test_a_map_on_the_models_own_uvs_beside_a_gltf(tmp_path):
    """The bottle's own TEXCOORD_0 carries the bake; its ORM's artist AO is multiplied in (an image of the
    output's folder, as a .gltf names it)."""
    out = tmp_path / "bottle.gltf"
    bake(asset("WaterBottle/PF_WaterBottle_MR.gltf"), out, DEFAULTS.replace(texture=256))
    found = view(out)
    assert all(m["aoMap"] and m["aoChannel"] == 0 for m in found["info"])
    assert_ao_shows_where_it_is(found)


def test_the_layout_beside_a_map_alone_shows_it(tmp_path):
    out = tmp_path / "blocks_ao.png"
    bake(SAMPLE, out, DEFAULTS.replace(texture=256, uv="generate"))
    found = view(tmp_path / "blocks_ao_layout.glb")
    assert all(m["aoMap"] for m in found["info"])
    assert_ao_shows_where_it_is(found)


@pytest.mark.parametrize("codec", ["draco", "meshopt"])
def test_compressed_outputs_show_their_ao(tmp_path, codec):
    """``--compress draco|meshopt``: three.js decodes the geometry with its DRACOLoader and MeshoptDecoder, and
    the AO shows, as vertex colours and as an occlusion map."""
    for texture, name in ((None, "v.glb"), (256, "t.glb")):
        out = tmp_path / name
        bake(SAMPLE, out, DEFAULTS.replace(texture=texture, compress=codec))
        found = view(out)
        assert found["info"] and all((m["aoMap"] if texture else m["color"]) for m in found["info"])
        assert_ao_shows_where_it_is(found)
