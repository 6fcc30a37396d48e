"""Outputs in a real viewer: Blender (Debian's package, headless) imports every output kind and finds the AO
where a user looks for it: the occlusion map wired into the material, on the right UV map, for texture bakes
and the uv encoding; the colour attribute, with the baked values, for COLOR_0 bakes."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from aobake.io.gltf import open_document
from aobake.pipeline import bake
from aobake.core.settings import DEFAULTS

from conftest import IN_CI, asset, read_image

SCRIPT = Path(__file__).parent / "blender" / "inspect_import.py"
SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def blender_import(path: Path, tmp_path: Path) -> dict:
    blender = shutil.which("blender")
    if blender is None:
        if IN_CI:
            pytest.fail("blender is not installed in CI (.ci/run installs Debian's package)")
        pytest.skip("blender not installed (apt-get install blender python3-numpy)")
    out = tmp_path / f"{path.stem}.blender.json"
    run = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "9", "--python", str(SCRIPT),
                          "--", str(path), str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and out.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    return json.loads(out.read_text())


def corner_colors(doc, mesh) -> np.ndarray:
    values = []
    for prim in mesh.primitives:
        colors = doc.accessor(prim.attributes.COLOR_0)[:, :3]
        values.append(colors[doc.accessor(prim.indices).reshape(-1)])
    return np.concatenate(values)


def occlusion_of(doc, material_name):
    material = next(m for m in doc.gltf.materials if m.name == material_name)
    return material.occlusionTexture


@pytest.mark.parametrize("name, suffix", [("Duck.glb", ".glb"), ("CesiumMilkTruck.glb", ".gltf"),
                                          ("spot/spot_triangulated.obj", ".glb")])
def test_blender_finds_the_occlusion_map(tmp_path, name, suffix):
    out = tmp_path / f"baked{suffix}"
    bake(asset(name), out, DEFAULTS.replace(texture=256))
    check_occlusion_map(out, tmp_path)


def test_blender_finds_a_high_to_low_bakes_map(tmp_path):
    out = tmp_path / "crate.glb"
    bake(SAMPLES / "crate_low.glb", out, DEFAULTS.replace(texture=256), high=SAMPLES / "crate_high.glb")
    check_occlusion_map(out, tmp_path)


def check_occlusion_map(out: Path, tmp_path: Path) -> None:
    """Blender finds every baked material's occlusion image, at its size and mean, on the right UV map."""
    doc = open_document(out)
    found = blender_import(out, tmp_path)
    baked = [m.name for m in doc.gltf.materials if m.occlusionTexture is not None]
    assert baked
    for material in baked:
        info = found["materials"][material]
        assert info is not None, f"{material}: no image on the occlusion input in Blender"
        assert info["size"] == [256, 256]
        occlusion = occlusion_of(doc, material)
        uri = doc.gltf.images[doc.gltf.textures[occlusion.index].source].uri
        pixels = read_image(out.parent / uri) if uri else None
        if pixels is not None:
            assert abs(info["mean_red"] - pixels[..., 0].mean()) < 1 / 255
        meshes = [m for m in found["meshes"].values() if material in m["materials"]]
        expected = None if occlusion.texCoord in (None, 0) else meshes[0]["uv_maps"][occlusion.texCoord]
        assert info["uv_map"] == expected, (material, info, occlusion.texCoord)


def test_blender_reads_the_colour_attribute(tmp_path):
    out = tmp_path / "truck.glb"
    bake(asset("CesiumMilkTruck.glb"), out, DEFAULTS.replace(encoding="color"))
    doc = open_document(out)
    found = blender_import(out, tmp_path)
    for mesh in doc.gltf.meshes:
        colors = found["meshes"][mesh.name]["colors"]
        assert colors, f"{mesh.name}: no colour attribute in Blender"
        attr = next(iter(colors.values()))
        ours = corner_colors(doc, mesh)
        assert attr["count"] == len(ours)
        assert np.abs(np.array(attr["mean"]) - ours.mean(axis=0)).max() < 1 / 255
        assert abs(attr["min"] - ours.min()) < 1 / 255


def test_blender_wires_the_uv_encodings_ramp(tmp_path):
    out = tmp_path / "duck_uv.glb"
    bake(asset("Duck.glb"), out, DEFAULTS.replace(encoding="uv"))
    doc = open_document(out)
    found = blender_import(out, tmp_path)
    for material in [m.name for m in doc.gltf.materials if m.occlusionTexture is not None]:
        info = found["materials"][material]
        assert info is not None and info["size"][1] == 1  # the 256 x 1 grey ramp
        k = occlusion_of(doc, material).texCoord
        meshes = [m for m in found["meshes"].values() if material in m["materials"]]
        assert info["uv_map"] == meshes[0]["uv_maps"][k]


def test_blender_imports_the_attribute_encoding(tmp_path):
    out = tmp_path / "duck_attr.glb"
    bake(asset("Duck.glb"), out, DEFAULTS.replace(encoding="attribute"))
    found = blender_import(out, tmp_path)
    assert found["meshes"], "the file must import (viewers ignore _OCCLUSION; nothing else may break)"


KINDS = [("color", None, ".glb"), ("uv", None, ".glb"), ("attribute", None, ".glb"), ("color", 256, ".glb"),
         ("color", 256, ".gltf")]


@pytest.mark.parametrize("encoding, texture, suffix", KINDS)
def test_validator_reports_zero_errors_for_every_output_kind(tmp_path, encoding, texture, suffix):
    """On a clean input (Duck: the validator finds no error in it), every kind of output is error-free."""
    from conftest import errors_of, validate

    source = asset("Duck.glb")
    assert not errors_of(validate(source)[0])
    out = tmp_path / f"duck{suffix}"
    bake(source, out, DEFAULTS.replace(encoding=encoding, texture=texture))
    report = validate(out)[0]
    assert not errors_of(report), report["issues"]["messages"][:5]
