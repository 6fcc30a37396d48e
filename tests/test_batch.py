"""Folder batches: discovery, per-folder config, failures isolated, manifest (skip / rebake), resume after a
kill, -j 1 = -j 2 = a Dask LocalCluster, byte for byte."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aobake.tools.batch import MANIFEST_NAME, Job, companions, discover, glob_regex, payload_of, plan, remove_stale_temporaries, run_batch
from aobake.pipeline import bake
from aobake.core.settings import DEFAULTS, resolve_settings

from conftest import asset

GOOD = ["Duck.glb", "TestScene.gltf", "capsule.obj", "teapot.obj", "sub/spot/spot_triangulated.obj"]


def aobake(*args, check_rc=None, **kw):
    run = subprocess.run([sys.executable, "-m", "aobake", "bake", *map(str, args)], capture_output=True,
                         text=True, **kw)
    if check_rc is not None:
        assert run.returncode == check_rc, run.stderr + run.stdout
    return run


@pytest.fixture
def folder(tmp_path) -> Path:
    """Good assets (with companions: .bin, .mtl, .jpg) and broken files made here; a folder config."""
    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    (src / "wip").mkdir()
    for name in ["Duck.glb", "TestScene.gltf", "TestScene.bin", "capsule.obj", "capsule.mtl", "capsule0.jpg",
                 "teapot.obj"]:
        shutil.copy(asset(name), src / name)
    shutil.copytree(asset("spot"), src / "sub" / "spot")
    (src / "sub" / "aobake.toml").write_text("radius_fraction = 0.05\n")
    (src / "wip" / "garbage.glb").write_bytes(b"glTF\x02\x00\x00\x00" + os.urandom(64))
    (src / "wip" / "truncated.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 3\n")
    (src / "wip" / "nan.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                         "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                                         "end_header\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    (src / "notes.txt").write_text("not a mesh")
    return src


def outputs_of(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != MANIFEST_NAME and not p.name.endswith(".json")}


def test_globs():
    assert glob_regex("*.glb").match("a/b/c.glb") and glob_regex("*.glb").match("c.glb")
    assert not glob_regex("*.glb").match("c.gltf")
    assert glob_regex("wip/**").match("wip/x/y.obj") and not glob_regex("wip/**").match("a/wip/y.obj")
    assert glob_regex("**/wip/*").match("a/wip/y.obj") and not glob_regex("a/*.obj").match("a/b/y.obj")


def test_discover_filters_and_never_enters_the_output(folder):
    (folder / "baked").mkdir()
    (folder / "baked" / "old.glb").write_bytes(b"")
    found = [p.relative_to(folder).as_posix() for p in discover(folder, folder / "baked")]
    assert found == ["Duck.glb", "TestScene.gltf", "capsule.obj", "sub/spot/spot_triangulated.obj", "teapot.obj",
                     "wip/garbage.glb", "wip/nan.ply", "wip/truncated.obj"]
    found = [p.relative_to(folder).as_posix() for p in
             discover(folder, folder / "baked", include=["*.glb", "*.obj"], exclude=["wip/**"])]
    assert found == ["Duck.glb", "capsule.obj", "sub/spot/spot_triangulated.obj", "teapot.obj"]


def test_companions_and_payload(folder, tmp_path):
    assert {p.name for p in companions(folder / "TestScene.gltf")} == {"TestScene.bin"}
    assert {p.name for p in companions(folder / "capsule.obj")} == {"capsule.mtl", "capsule0.jpg"}
    # a buffer one folder up keeps its relative place in the payload
    (tmp_path / "up" / "scenes").mkdir(parents=True)
    gltf = json.loads((folder / "TestScene.gltf").read_text())
    gltf["buffers"][0]["uri"] = "../TestScene.bin"
    (tmp_path / "up" / "scenes" / "s.gltf").write_text(json.dumps(gltf))
    shutil.copy(folder / "TestScene.bin", tmp_path / "up" / "TestScene.bin")
    source = tmp_path / "up" / "scenes" / "s.gltf"
    job = Job(source, "s.gltf", tmp_path / "o.glb", companions(source), DEFAULTS, "k", 0)
    assert sorted(payload_of(job)) == ["TestScene.bin", "_/s.gltf"]


def test_output_on_input_is_refused(folder):
    from aobake.core.errors import OutputError

    with pytest.raises(OutputError, match="output folder is the input folder"):
        plan(folder, folder)
    # a .glb named like its input's output beside an .obj of the same name: distinct names, no clash
    shutil.copy(folder / "teapot.obj", folder / "Duck.obj")
    jobs, refused = plan(folder, folder / "out")
    names = sorted(j.output.relative_to(folder / "out").as_posix() for j in jobs)
    assert "Duck.glb.glb" in names and "Duck.obj.glb" in names and not refused


def test_batch_end_to_end(folder, tmp_path):
    out = tmp_path / "out"
    report = tmp_path / "batch.json"
    run = aobake(folder, "-o", out, "-j", "2", "--report", report, check_rc=1)
    data = json.loads(report.read_text())
    status = {f["rel"]: f["status"] for f in data["files"]}
    assert status == {**{g: "baked" for g in GOOD}, "wip/garbage.glb": "failed", "wip/nan.ply": "failed",
                      "wip/truncated.obj": "failed"}
    errors = {f["rel"]: f["error"] for f in data["files"] if f["error"]}
    assert all(str(folder / rel) in message for rel, message in errors.items())  # each error names its file
    assert "internal error" not in run.stderr + run.stdout
    assert "3 failed" in run.stdout and "5 baked" in run.stdout
    for g in GOOD:
        assert (out / g).with_suffix(".glb").stat().st_size > 0
    assert not (out / "wip").exists()  # failures leave nothing, not even a folder
    # the folder config applied to its subtree: the same bytes as a single bake with that setting
    single = tmp_path / "spot.glb"
    bake(folder / "sub/spot/spot_triangulated.obj", single, resolve_settings([("t", {"radius_fraction": 0.05})]))
    assert single.read_bytes() == (out / "sub/spot/spot_triangulated.glb").read_bytes()
    assert oct((out / "Duck.glb").stat().st_mode & 0o777) != oct(0o600)

    # a second run skips everything that succeeded; failures are retried (and fail again)
    started = time.perf_counter()
    again = aobake(folder, "-o", out, "--exclude", "wip/**", check_rc=0)
    print(f"second run (all skipped): {time.perf_counter() - started:.2f} s")
    assert "0 baked, 5 skipped" in again.stdout
    # touch without change: still skipped (content hashes, not mtimes); a changed companion rebakes only its asset
    os.utime(folder / "Duck.glb")
    with open(folder / "capsule.mtl", "a") as fh:
        fh.write("\n# edited\n")
    third = aobake(folder, "-o", out, "--exclude", "wip/**", "--report", report, check_rc=0)
    status = {f["rel"]: f["status"] for f in json.loads(report.read_text())["files"]}
    assert status == {**{g: "skipped" for g in GOOD}, "capsule.obj": "baked"}, third.stdout
    # settings are part of the key; --force rebakes all
    aobake(folder, "-o", out, "--exclude", "wip/**", "--report", report, "--force", check_rc=0)
    assert all(f["status"] == "baked" for f in json.loads(report.read_text())["files"])
    # a damaged output is noticed and rebaked
    (out / "teapot.glb").write_bytes(b"oops")
    aobake(folder, "-o", out, "--exclude", "wip/**", "--report", report, check_rc=0)
    status = {f["rel"]: f["status"] for f in json.loads(report.read_text())["files"]}
    assert status["teapot.obj"] == "baked" and status["Duck.glb"] == "skipped"


def test_fail_fast_and_exit_code(folder, tmp_path):
    out = tmp_path / "out"
    shutil.copy(folder / "teapot.obj", folder / "zz.obj")  # sorted after wip/
    run = aobake(folder, "-o", out, "-j", "1", "--include", "wip/*", "--include", "zz.obj", "--fail-fast",
                 check_rc=1)
    assert "1 failed" in run.stdout and not (out / "zz.glb").exists(), run.stdout


def test_any_worker_count_gives_the_same_bytes(folder, tmp_path):
    jobs, refused = plan(folder, tmp_path / "a", exclude=["wip/**"])
    run_batch(jobs, refused, tmp_path / "a", workers=1)
    jobs, refused = plan(folder, tmp_path / "b", exclude=["wip/**"])
    result = run_batch(jobs, refused, tmp_path / "b", workers=2, memory_budget=1)  # memory-bound: one at a time
    assert result.counts() == {"baked": 5, "skipped": 0, "failed": 0}
    assert outputs_of(tmp_path / "a") == outputs_of(tmp_path / "b")


def test_killed_batch_resumes_to_the_same_outputs(folder, tmp_path):
    for k in range(3):  # more files, so the kill lands mid-batch
        shutil.copy(folder / "teapot.obj", folder / f"teapot{k}.obj")
    clean = tmp_path / "clean"
    aobake(folder, "-o", clean, "--exclude", "wip/**", "-j", "1", check_rc=0)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "aobake", "bake", str(folder), "-o", str(out), "--exclude",
                             "wip/**", "-j", "1", "-q"], start_new_session=True)
    manifest = out / MANIFEST_NAME
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if manifest.is_file() and len(json.loads(manifest.read_text() or "{}").get("files", {})) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(json.loads(manifest.read_text())["files"])
    assert 0 < done < 8, "the kill should land mid-batch"
    resumed = aobake(folder, "-o", out, "--exclude", "wip/**", "-j", "1", check_rc=0)
    assert f"{done} skipped" in resumed.stdout
    assert outputs_of(out) == outputs_of(clean)
    assert not [p for p in out.rglob("*.tmp")]


def test_stale_temporaries_are_removed(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / ".model.glb.k2j3h4g5.tmp").write_bytes(b"half")
    (tmp_path / "a" / "model.glb").write_bytes(b"whole")
    assert remove_stale_temporaries(tmp_path) == 1
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["model.glb"]


def test_dask_local_cluster_gives_the_same_bytes(folder, tmp_path):
    distributed = pytest.importorskip("distributed")
    jobs, refused = plan(folder, tmp_path / "local", exclude=["wip/**"])
    run_batch(jobs, refused, tmp_path / "local", workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        run = aobake(folder, "-o", tmp_path / "dask", "--scheduler", cl.scheduler_address, check_rc=1)
    assert "5 baked" in run.stdout and "3 failed" in run.stdout
    assert str(folder / "wip" / "garbage.glb") in run.stdout  # errors name the client's file
    assert outputs_of(tmp_path / "local") == outputs_of(tmp_path / "dask")


def test_batch_flags_need_a_folder(tmp_path):
    run = aobake(asset("Duck.glb"), tmp_path / "d.glb", "-j", "2", check_rc=2)
    assert "--jobs is for folder batches" in run.stderr
    run = aobake(asset("Duck.glb"), check_rc=2)
    assert "missing the output" in run.stderr


def test_unknown_folder_config_key_fails_its_subtree_only(folder, tmp_path):
    (folder / "sub" / "aobake.toml").write_text("radius_fraktion = 0.05\n")
    out = tmp_path / "out"
    jobs, refused = plan(folder, out, exclude=["wip/**"])
    assert [o.rel for o in refused] == ["sub/spot/spot_triangulated.obj"]
    assert "radius_fraktion" in refused[0].error and "aobake.toml" in refused[0].error
    assert len(jobs) == 4  # the rest of the batch goes on


def test_flags_override_folder_configs(folder, tmp_path):
    jobs, _ = plan(folder, tmp_path / "out", exclude=["wip/**"], flags={"radius_fraction": 0.2})
    spot = next(j for j in jobs if j.rel.startswith("sub/"))
    assert spot.settings.radius_fraction == 0.2  # the folder's 0.05 is overridden by the flag
    duck = next(j for j in jobs if j.rel == "Duck.glb")
    assert duck.key != next(j for j in plan(folder, tmp_path / "o2", exclude=["wip/**"])[0] if j.rel == "Duck.glb").key


def test_terminal_progress_bar_and_plain_lines(capsys):
    """The bar (a terminal) shows done/total and the files in flight with their stage; plain lines otherwise."""
    from aobake.tools.batch import Outcome
    from aobake.tools.batch_cli import Display, summary

    for terminal in (True, False):
        display = Display(quiet=False, verbose=True, terminal=terminal)
        events = display.events()
        events.planned([None, None], [])
        events.stage("a.glb", "sdf")
        events.finished(Outcome("a.glb", "baked", 1.5, warnings=("w",)))
        events.finished(Outcome("b.obj", "failed", error="b.obj: broken"))
        display.close()
    err = capsys.readouterr().err
    assert "2/2" in err and "a.glb: sdf" in err and "[2/2] failed  b.obj: b.obj: broken" in err
    table = summary([Outcome("a.glb", "baked", 1.5, warnings=("w",)), Outcome("b.obj", "skipped")], 2.0)
    assert "1 baked, 1 skipped" in table and "1: w" in table
    quiet = Display(quiet=True, verbose=False, terminal=True)
    quiet.events().planned([None], [])
    quiet.events().finished(Outcome("a.glb", "baked"))
    assert capsys.readouterr().err == ""


# -- pair batches: LOWS/ -o OUT/ --high HIGHS/ (aobake/tools/batch/pairs.py) --------------------------------

@pytest.fixture
def pairs(tmp_path) -> tuple[Path, Path]:
    """Low-poly files and high-poly files paired by name: the sample crate in a sub-folder (x_low / x_high),
    a second pair by bare name (lid_low / lid), a low-poly file with no partner, a high-poly file with none,
    and a broken high-poly file."""
    from conftest import ROOT

    lows, highs = tmp_path / "lows", tmp_path / "highs"
    (lows / "props").mkdir(parents=True)
    (highs / "props").mkdir(parents=True)
    shutil.copy(ROOT / "samples" / "crate_low.glb", lows / "props" / "crate_low.glb")
    shutil.copy(ROOT / "samples" / "crate_high.glb", highs / "props" / "crate_high.glb")
    shutil.copy(ROOT / "samples" / "crate_low.glb", lows / "lid_low.glb")
    shutil.copy(ROOT / "samples" / "crate_high.glb", highs / "LID.glb")
    shutil.copy(ROOT / "samples" / "crate_low.glb", lows / "barrel_low.glb")
    shutil.copy(ROOT / "samples" / "blocks.glb", highs / "lonely_high.glb")
    shutil.copy(ROOT / "samples" / "crate_low.glb", lows / "broken_low.glb")
    (highs / "broken_high.glb").write_bytes(b"glTF\x02\x00\x00\x00" + os.urandom(64))
    return lows, highs


def test_a_pair_batch_bakes_each_low_from_its_high(pairs, tmp_path):
    lows, highs = pairs
    out, report = tmp_path / "out", tmp_path / "r.json"
    run = aobake(lows, "-o", out, "--high", highs, "--texture", "64", "--report", report, check_rc=1)
    data = json.loads(report.read_text())
    status = {f["rel"]: f["status"] for f in data["files"]}
    assert status == {"props/crate_low.glb": "baked", "lid_low.glb": "baked", "barrel_low.glb": "failed",
                      "broken_low.glb": "failed"}
    errors = {f["rel"]: f["error"] for f in data["files"] if f["error"]}
    assert "no high-poly file pairs with it" in errors["barrel_low.glb"]
    assert str(highs / "broken_high.glb") in errors["broken_low.glb"]  # the error names the high-poly file
    assert data["unpaired_high"] == ["lonely_high.glb"] and "lonely_high.glb" in run.stderr
    manifest = json.loads((out / MANIFEST_NAME).read_text())["files"]
    entry = manifest["props/crate_low.glb"]
    assert entry["high"] == str(highs / "props" / "crate_high.glb")
    assert entry["projection"]["projected_hits"] > 0 and entry["projection"]["projected_misses"] == 0
    # the same bytes as the single high-to-low bake
    single = tmp_path / "single" / "crate_low.glb"  # (the image's name is the output's)
    single.parent.mkdir()
    bake(lows / "props" / "crate_low.glb", single, DEFAULTS.replace(texture=64),
         high=highs / "props" / "crate_high.glb")
    assert single.read_bytes() == (out / "props" / "crate_low.glb").read_bytes()
    # resume: unchanged pairs are skipped; a changed high-poly file bakes its pair again
    again = aobake(lows, "-o", out, "--high", highs, "--texture", "64", check_rc=1)
    assert "0 baked, 2 skipped" in again.stdout
    shutil.copy(lows / "props" / "crate_low.glb", highs / "LID.glb")  # (any other mesh)
    third = aobake(lows, "-o", out, "--high", highs, "--texture", "64", check_rc=1)
    assert "1 baked, 1 skipped" in third.stdout


def test_a_pair_batch_gives_the_same_bytes_with_workers_and_on_a_cluster(pairs, tmp_path):
    distributed = pytest.importorskip("distributed")
    lows, highs = pairs
    aobake(lows, "-o", tmp_path / "one", "--high", highs, "--texture", "64", "-j", "1", check_rc=1)
    aobake(lows, "-o", tmp_path / "two", "--high", highs, "--texture", "64", "-j", "2", check_rc=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        aobake(lows, "-o", tmp_path / "dask", "--high", highs, "--texture", "64", "--scheduler",
               cl.scheduler_address, check_rc=1)
    one = outputs_of(tmp_path / "one")
    assert set(one) == {"props/crate_low.glb", "lid_low.glb"}
    assert one == outputs_of(tmp_path / "two") == outputs_of(tmp_path / "dask")


def test_a_pair_batch_needs_one_high_folder(pairs, tmp_path):
    lows, highs = pairs
    run = aobake(lows, "-o", tmp_path / "o", "--high", highs / "LID.glb", check_rc=2)
    assert "one --high folder" in run.stderr
    run = aobake(lows, "-o", tmp_path / "o", "--high", highs, "--cage", highs / "LID.glb", check_rc=2)
    assert "--cage" in run.stderr
    assert not (tmp_path / "o").exists()
