"""Kernels compiled ahead (aobake/tools/warm.py, run by the build backend tools/packaging/backend.py at an
editable install): after the warm-up, the bakes a new user makes first compile nothing."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_backend_asks_for_the_projects_dependencies_and_can_be_told_not_to(monkeypatch):
    sys.path.insert(0, str(ROOT / "tools" / "packaging"))
    try:
        import backend
    finally:
        sys.path.pop(0)
    with open(ROOT / "pyproject.toml", "rb") as fh:
        project = tomllib.load(fh)
    assert project["build-system"]["build-backend"] == "backend"
    assert project["build-system"]["backend-path"] == ["tools/packaging"]
    monkeypatch.delenv("AOBAKE_NO_WARM", raising=False)
    assert backend.warm_requires() == project["project"]["dependencies"]
    monkeypatch.setenv("AOBAKE_NO_WARM", "1")
    assert backend.warm_requires() == []


@pytest.mark.slow
def test_after_the_warm_up_a_first_bake_compiles_no_kernel(tmp_path):
    """The warm-up in a numba cache of its own (everything compiled from nothing), then the first bakes of a
    new user in that cache: numba saves nothing new, so it compiled nothing (NUMBA_DEBUG_CACHE names every
    kernel it saves)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "aobake.tools.warm"], env=env, capture_output=True, text=True,
                         timeout=900)
    assert run.returncode == 0, run.stderr[-2000:]
    assert any((tmp_path / "cache").rglob("*.nbi"))
    sample = ROOT / "samples" / "blocks.glb"
    for args in (["--texture", "512"], [], ["--texture", "256", "--quality", "best"],
                 ["--texture", "256", "--maps", "ao,bent-normal,thickness"]):
        bake = subprocess.run([sys.executable, "-m", "aobake", "bake", str(sample), str(tmp_path / "out.glb"), *args,
                               "-q"], env={**env, "NUMBA_DEBUG_CACHE": "1"}, capture_output=True, text=True,
                              timeout=600)
        assert bake.returncode == 0, bake.stderr[-2000:]
        saved = [line for line in bake.stdout.splitlines() + bake.stderr.splitlines() if "data saved" in line]
        assert saved == [], (args, saved)
