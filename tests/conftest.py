"""Shared fixtures: the asset corpus, the Khronos validator, small procedural meshes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ASSETS = Path(os.environ.get("AOBAKE_ASSETS", ROOT.parent / "shared" / "assets"))
VALIDATOR = ROOT / "tools" / "validator"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

MESH_FILES = sorted(
    p.relative_to(ASSETS).as_posix() for p in ASSETS.rglob("*")
    if p.suffix.lower() in (".gltf", ".glb", ".obj", ".ply", ".stl", ".off")
) if ASSETS.is_dir() else []
GLTF_FILES = [p for p in MESH_FILES if p.lower().endswith((".gltf", ".glb"))]


def asset(name: str) -> Path:
    path = ASSETS / name
    if not path.exists():
        if IN_CI:
            pytest.fail(f"asset {path} missing in CI")
        pytest.skip(f"asset {path} not available")
    return path


def validate(*paths: Path) -> list[dict]:
    """Run the official Khronos glTF validator; returns one report per file."""
    node = shutil.which("node")
    if node is None or not (VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        message = "gltf-validator not installed (npm ci --prefix tools/validator)"
        if IN_CI:
            pytest.fail(message)
        pytest.skip(message)
    out = subprocess.run([node, str(VALIDATOR / "validate.mjs"), *map(str, paths)], capture_output=True,
                         text=True, check=True, timeout=300)
    return json.loads(out.stdout)


def errors_of(report: dict) -> set[tuple[str, str]]:
    return {(m["code"], m.get("pointer", "")) for m in report["issues"]["messages"] if m["severity"] == 0}


@pytest.fixture
def assets_dir() -> Path:
    if not ASSETS.is_dir():
        if IN_CI:
            pytest.fail(f"{ASSETS} missing in CI")
        pytest.skip("asset corpus not available")
    return ASSETS


def box_mesh(lo, hi):
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return m
