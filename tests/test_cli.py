"""The CLI in-process (exact exit codes and messages), and once through the installed command."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aobake.tools.cli import main

from conftest import ROOT, asset

SAMPLE = ROOT / "samples" / "blocks.glb"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_bake_sample_and_report(tmp_path):
    out, report = tmp_path / "blocks_ao.glb", tmp_path / "r.json"
    result = run("bake", SAMPLE, out, "--report", report, "-v")
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.stdout
    assert "sdf" in result.stderr and ("nodes computed" in result.stderr or "taps evaluated exactly" in result.stderr)
    data = json.loads(report.read_text())
    assert data["settings"]["taps"] == 5 and data["counts"]["samples"] > 0
    assert set(data["timings"]) >= {"load", "samples", "sdf", "ao", "write", "total"}
    assert 0 <= data["ao"]["min"] <= data["ao"]["mean"] <= data["ao"]["max"] <= 1


def test_obj_to_glb_with_radius_and_up(tmp_path):
    out = tmp_path / "bunny.glb"
    result = run("bake", asset("bunny.ply"), out, "--radius", "0.01", "--up", "+z", "--sky")
    assert result.exit_code == 0, result.output
    assert "radius 0.01" in result.stdout


def test_ply_out_has_vertex_colours(tmp_path):
    import trimesh

    out = tmp_path / "m.ply"
    assert run("bake", asset("bunny.ply"), out, "--method", "exact").exit_code == 0
    mesh = trimesh.load(out, process=False)
    assert mesh.visual.vertex_colors.shape[0] == len(mesh.vertices)
    assert "ao" in mesh.metadata["_ply_raw"]["vertex"]["data"].dtype.names


@pytest.mark.parametrize("args, code, message", [
    (["--taps", "1"], 2, "--taps"),
    (["--radius", "1", "--radius-fraction", "0.2"], 2, "--radius and --radius-fraction can not be used together"),
    (["--method", "magic"], 2, "'magic' is not one of"),
])
def test_bad_settings_are_usage_errors(tmp_path, args, code, message):
    result = run("bake", SAMPLE, tmp_path / "o.glb", *args)
    assert result.exit_code == code
    assert message in result.output
    assert not (tmp_path / "o.glb").exists()


def test_bad_input_exit_code(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00\x10\x00\x00\x00garbage")
    result = run("bake", bad, tmp_path / "o.glb")
    assert result.exit_code == 3
    assert "bad.glb" in result.stderr
    assert not (tmp_path / "o.glb").exists()
    assert run("bake", tmp_path / "missing.obj", tmp_path / "o.glb").exit_code == 3


def test_output_problems_fail_before_baking(tmp_path):
    src = tmp_path / "in.glb"
    shutil.copy(SAMPLE, src)
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    same = run("bake", src, src)
    assert same.exit_code == 1 and "output is the input" in same.stderr
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest
    missing = run("bake", src, tmp_path / "nope" / "o.glb")
    assert missing.exit_code == 1 and "does not exist" in missing.stderr
    assert run("bake", src, tmp_path / "o.fbx").exit_code == 1
    bad_report = run("bake", src, tmp_path / "o.glb", "--report", tmp_path / "nope" / "r.json")
    assert bad_report.exit_code == 1 and "does not exist" in bad_report.stderr
    assert not (tmp_path / "o.glb").exists()  # refused before baking, not after


def test_config_file(tmp_path):
    cfg = tmp_path / "aobake.toml"
    cfg.write_text("taps = 7\nradius_fraction = 0.05\n")
    report = tmp_path / "r.json"
    result = run("bake", SAMPLE, tmp_path / "o.glb", "--config", cfg, "--report", report, "--taps", "6")
    assert result.exit_code == 0, result.output
    settings = json.loads(report.read_text())["settings"]
    assert settings["taps"] == 6 and settings["radius_fraction"] == 0.05  # flag beats file
    cfg.write_text("tapz = 7\n")
    bad = run("bake", SAMPLE, tmp_path / "o2.glb", "--config", cfg)
    assert bad.exit_code == 2 and "unknown setting(s) 'tapz'" in bad.stderr


def test_info(tmp_path):
    result = run("info", asset("CesiumMilkTruck.glb"))
    assert result.exit_code == 0
    assert "nodes:       5" in result.stdout and "UV set" in result.stdout and "watertight" in result.stdout
    as_json = json.loads(run("info", asset("igea.ply"), "--json").stdout)
    assert as_json["triangles"] == 268_686 and as_json["watertight"]


def test_installed_command_end_to_end(tmp_path):
    exe = Path(sys.executable).parent / "aobake"
    if not exe.exists():
        exe = shutil.which("aobake")
    assert exe, "the aobake command is not installed (pip install -e .)"
    out = tmp_path / "blocks_ao.glb"
    proc = subprocess.run([str(exe), "bake", str(SAMPLE), str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert out.exists() and proc.stdout.startswith("wrote")
    shim = subprocess.run([sys.executable, str(ROOT / "cli.py"), "--version"], capture_output=True, text=True)
    assert shim.returncode == 0 and "aobake" in shim.stdout
    # The entry point exits without the interpreter's teardown: output flushed, exit codes kept.
    assert out.read_bytes()[:4] == b"glTF"
    for args, code, text in ((["bake", str(tmp_path / "missing.obj"), str(out)], 3, "file not found"),
                             (["bake", str(SAMPLE), str(out), "--rays", "5"], 2, "--rays")):
        proc = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300)
        assert proc.returncode == code and text in proc.stderr, (proc.returncode, proc.stderr)
    proc = subprocess.run([sys.executable, "-m", "aobake", "info", str(SAMPLE)], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout == run("info", SAMPLE).output  # every line reached the pipe


def test_texture_bake_from_the_command_line(tmp_path):
    out, report = tmp_path / "b.gltf", tmp_path / "r.json"
    result = run("bake", SAMPLE, out, "--texture", 64, "--supersample", 2, "--bit-depth", 16, "--padding", 3,
                 "--report", report, "-v")
    assert result.exit_code == 0, result.output
    assert "texel samples" in result.stdout and "generated (xatlas)" in result.stderr
    data = json.loads(report.read_text())
    assert data["settings"]["texture"] == 64 and data["settings"]["bit_depth"] == 16
    assert data["uv"][0]["uv"] == "generated (xatlas)" and "uv" in data["timings"]
    assert (tmp_path / "b_ao.png").exists()


@pytest.mark.parametrize("args,code,message", [
    (["--texture", "64", "OUT.ply"], 1, "glb or .gltf"),
    (["--texture", "64", "--uv", "5", "OUT.glb"], 2, "TEXCOORD_5"),
    (["--texture", "4", "OUT.glb"], 2, "--texture"),
    (["--texture", "64", "--format", "tiff", "OUT.glb"], 2, "--format"),
])
def test_texture_flag_errors(tmp_path, args, code, message):
    args = [str(tmp_path / a) if a.startswith("OUT") else a for a in args]
    result = run("bake", SAMPLE, *args[-1:], *args[:-1])
    assert result.exit_code == code, result.output
    assert message in result.output
    assert not any(tmp_path.iterdir())


def test_info_says_which_uvs_a_texture_bake_takes():
    result = run("info", asset("Duck.glb"))
    assert result.exit_code == 0, result.output
    assert "texture bake" in result.stdout and "overlap" in result.stdout
    data = json.loads(run("info", asset("WaterBottle/PF_WaterBottle_MR.gltf"), "--json").stdout)
    assert data["texture_uv"][0]["uv"] == "TEXCOORD_0"


def test_the_help_says_what_each_preset_evaluates():
    """`--quality`'s help names every preset with what it evaluates, and that every one ray traces the
    samples no field can see: so `exact` is the exact SDF's formula everywhere but there."""
    from aobake.core.settings import HIDDEN_NOTE, PRESET_EVALUATES, PRESETS

    text = " ".join(run("bake", "--help").output.split())
    assert set(PRESET_EVALUATES) == set(PRESETS)
    for name, what in PRESET_EVALUATES.items():
        assert f"{name}: {what}" in text
    assert HIDDEN_NOTE in text


def test_quality_exact_ray_traces_what_no_field_sees_as_its_help_says():
    """The teapot's parts pass into one another: with `--quality exact` the vertices inside another part
    get the ray tracer's answer (counted), and with `--hidden-rays 0` the exact SDF's, which differs."""
    import aobake

    path = asset("teapot.obj")
    exact = aobake.compute_ao(path, quality="exact")
    formula = aobake.compute_ao(path, quality="exact", hidden_rays=0)
    assert exact.report.counts["hidden_samples_ray_traced"] > 100
    assert formula.report.counts["hidden_samples_ray_traced"] == 0
    assert np.abs(exact.vertex_ao - formula.vertex_ao).max() > 0.1
