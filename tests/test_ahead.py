"""Work ahead in a forked child (aobake.core.ahead): the child's result or error comes back; where forking
is not allowed, or the child dies, the work runs in the parent; a CLI high-to-low texture bake, whose
layout is unwrapped so, writes what the in-process bake computes."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from aobake.core import ahead
from aobake.core.errors import SettingsError

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork on this platform: work ahead runs inline")


def _pid_and_square(x):
    return os.getpid(), np.arange(x) ** 2


def _refuse(name):
    raise SettingsError(f"{name}: refused")


def _die():
    os._exit(3)


@pytest.fixture
def forking(monkeypatch):
    monkeypatch.setattr(ahead, "can_fork", lambda: True)


def test_the_child_does_the_work_and_sends_it_back(forking):
    job = ahead.Ahead(_pid_and_square, 5)
    assert job.forked
    pid, squares = job.result()
    assert pid != os.getpid() and squares.tolist() == [0, 1, 4, 9, 16]


def test_the_childs_error_is_raised_in_the_parent(forking):
    job = ahead.Ahead(_refuse, "crate.glb")
    with pytest.raises(SettingsError, match="crate.glb: refused"):
        job.result()


def test_a_child_that_dies_leaves_the_work_to_the_parent(forking, monkeypatch):
    calls = []
    job = ahead.Ahead(lambda: calls.append(os.getpid()) or _die())
    monkeypatch.setattr(job, "_work", lambda: "done here")
    assert job.result() == "done here"


def test_where_forking_is_not_allowed_the_work_runs_at_result(monkeypatch):
    monkeypatch.setattr(ahead, "_ALLOWED", False)
    job = ahead.Ahead(_pid_and_square, 3)
    assert not job.forked
    assert job.result()[0] == os.getpid()


def test_a_command_line_pair_bake_unwrapped_ahead_writes_the_in_process_bake(tmp_path):
    """The command line forks the unwrap (its process allows it): the AO image equals compute_ao's."""
    import trimesh

    from conftest import read_image
    from aobake.pipeline import compute_ao

    high = trimesh.creation.icosphere(4)
    high.export(tmp_path / "high.ply")
    trimesh.creation.icosphere(1).export(tmp_path / "low.ply")
    out, report = tmp_path / "ao.png", tmp_path / "r.json"
    code = ("import aobake.core.ahead as a, aobake.tools.cli as c; made = []; real = a.Ahead.__init__\n"
            "def spy(self, *args): real(self, *args); made.append(self.forked)\n"
            "a.Ahead.__init__ = spy\n"
            "import atexit, sys\n"
            f"try:\n    c.main({[ 'bake', str(tmp_path / 'low.ply'), str(out), '--high', str(tmp_path / 'high.ply'), '--texture', '64', '--uv', 'generate', '--report', str(report), '-q']!r}, standalone_mode=False)\n"
            "finally:\n    print('forked', made)\n")
    run = subprocess.run([sys.executable, "-c", "from aobake.core.budget import tune_command_line; tune_command_line()\n" + code],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "forked [True]" in run.stdout
    baked = compute_ao(tmp_path / "low.ply", high=tmp_path / "high.ply", texture=64, uv="generate")
    image = read_image(out)
    assert json.loads(report.read_text())["counts"]["samples"] > 0
    pixels = (image[..., 0] if image.ndim == 3 else image).astype(np.float64)
    pixels = pixels / 255 if pixels.max() > 1 else pixels
    assert np.abs(pixels - baked.images[0].values).max() <= 0.5 / 255 + 1e-6
