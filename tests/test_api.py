"""The Python API: ``aobake.bake`` with keyword settings, ``aobake.compute_ao`` against what ``bake`` writes,
and the command line as one of its callers."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from click.testing import CliRunner

import aobake
from aobake.core.errors import SettingsError
from aobake.core.settings import DEFAULTS, bake_settings, resolve_settings
from aobake.io.gltf import open_document
from aobake.io.image import decode, image_bytes
from aobake.io.load import load_scene
from aobake.tools.cli import main

from conftest import ROOT, asset

SAMPLE = ROOT / "samples" / "blocks.glb"


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_keyword_settings_bake_what_settings_objects_bake(tmp_path):
    by_name, by_object = tmp_path / "a.glb", tmp_path / "b.glb"
    report = aobake.bake(SAMPLE, by_name, encoding="attribute", radius_fraction=0.05)
    aobake.bake(SAMPLE, by_object, DEFAULTS.replace(encoding="attribute", radius_fraction=0.05))
    assert digest(by_name) == digest(by_object)
    assert report.outputs == (str(by_name),) and report.settings["radius_fraction"] == 0.05
    aobake.bake(SAMPLE, tmp_path / "c.glb")
    assert digest(by_name) != digest(tmp_path / "c.glb")  # the settings did reach the bake


def test_quality_preset_then_changes():
    assert bake_settings(None, {"quality": "high"}) == resolve_settings(quality="high")
    mixed = bake_settings(DEFAULTS.replace(taps=7), {"quality": "draft", "cell_ratio": 0.5})
    assert mixed.taps == 7 and mixed.cell_ratio == 0.5  # the preset sets the cell; the change wins


def test_unknown_or_bad_setting_is_a_settings_error(tmp_path):
    with pytest.raises(SettingsError, match="radius_fraktion"):
        aobake.bake(SAMPLE, tmp_path / "x.glb", radius_fraktion=0.1)
    with pytest.raises(SettingsError, match="taps"):
        aobake.compute_ao(SAMPLE, taps=1)
    assert not (tmp_path / "x.glb").exists()


def test_compute_ao_vertex_is_what_bake_writes(tmp_path):
    """The per-vertex AO compute_ao returns is, value for value, the _OCCLUSION attribute bake writes."""
    out = tmp_path / "ao.glb"
    aobake.bake(SAMPLE, out, encoding="attribute")
    baked = aobake.compute_ao(SAMPLE)
    doc = open_document(out)
    assert baked.images == () and baked.vertex_ao.shape == (len(baked.scene.vertices),)
    for part in baked.scene.parts:
        prim = doc.gltf.meshes[doc.gltf.nodes[part.node].mesh].primitives[part.primitive]
        written = doc.accessor(prim.attributes._OCCLUSION)[:, 0]
        mine = baked.vertex_ao[part.vertex_offset: part.vertex_offset + part.vertex_count]
        assert np.array_equal(written, mine.astype(np.float32)), part.name
    assert baked.vertex_ao.min() < 0.9  # the blocks do occlude each other (so the comparison means something)


def test_compute_ao_texture_is_the_image_bake_writes(tmp_path):
    """Each AO image compute_ao returns, quantised as the writer does, is the PNG in the baked glTF."""
    out = tmp_path / "duck.glb"
    aobake.bake(asset("Duck.glb"), out, texture=128)
    baked = aobake.compute_ao(asset("Duck.glb"), texture=128)
    assert baked.vertex_ao is None and len(baked.images) == 1
    image = baked.images[0]
    assert image.values.shape == (128, 128) and image.covered.shape == (128, 128) and image.covered.any()
    doc = open_document(out)
    material = doc.gltf.materials[doc.gltf.meshes[0].primitives[0].material]
    blob, _ = image_bytes(doc, material.occlusionTexture.index)
    png = np.rint(decode(blob)[:, :, 0] * 255)
    assert np.array_equal(png, np.rint(np.clip(image.values, 0, 1) * 255))


def test_compute_ao_takes_a_loaded_scene_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scene = load_scene(SAMPLE)
    a = aobake.compute_ao(scene)
    b = aobake.compute_ao(SAMPLE)
    assert a.scene is scene and np.array_equal(a.vertex_ao, b.vertex_ao)
    assert a.report.outputs == () and "write" not in a.report.timings
    assert list(tmp_path.iterdir()) == []


def test_the_command_line_calls_the_api(tmp_path, monkeypatch):
    calls = []
    real = aobake.bake

    def spy(input_path, output_path, settings=None, **kwargs):
        calls.append(settings)
        return real(input_path, output_path, settings, **kwargs)

    monkeypatch.setattr(aobake, "bake", spy)
    result = CliRunner().invoke(main, ["bake", str(SAMPLE), str(tmp_path / "o.glb"), "--taps", "7", "-q"])
    assert result.exit_code == 0, result.output
    assert len(calls) == 1 and calls[0].taps == 7


def test_the_reports_mean_stays_between_min_and_max():
    """numpy's mean of 3,208 equal values (the alligator's AO by its exact taps) rounds past their max."""
    from aobake.report import _summary

    values = np.full(3208, 0.9999999926136574)
    assert values.mean() > values.max()  # (the rounding this guards against)
    summary = _summary(values)
    assert summary["min"] <= summary["mean"] <= summary["max"] == values.max()
