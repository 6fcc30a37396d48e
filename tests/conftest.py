"""Shared fixtures: the asset corpus, the Khronos validator, small procedural meshes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck
from hypothesis import settings as hypothesis_settings

ROOT = Path(__file__).resolve().parents[1]
ASSETS = Path(os.environ.get("AOBAKE_ASSETS", ROOT.parent / "shared" / "assets"))
VALIDATOR = ROOT / "tools" / "validator"
MIKKTSPACE = ROOT / "tools" / "mikktspace"
VIEWER = ROOT / "tools" / "viewer"  # three.js in a headless Chromium (tests/test_web_viewer.py)
GLTF_TRANSFORM = ROOT / "tools" / "gltf-transform"  # the glTF-Transform CLI: compressed inputs (test_compressed.py)
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

# Hypothesis draws the same examples on every run and every machine ("repro", the default, CI's too): a
# property test that fails, fails every time, for a reason, never by chance of the draw.  "explore" draws
# anew each run (and keeps what it found in .hypothesis/) to look for new counterexamples; pin each one it
# finds with @example, then fix the baker or the test's stated precision:
#     HYPOTHESIS_PROFILE=explore python -m pytest tests/test_properties.py
hypothesis_settings.register_profile("repro", derandomize=True, database=None, deadline=None, print_blob=True,
                                     suppress_health_check=[HealthCheck.too_slow])
hypothesis_settings.register_profile("explore", derandomize=False, deadline=None, print_blob=True,
                                     suppress_health_check=[HealthCheck.too_slow])
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repro"))

MESH_FILES = sorted(
    p.relative_to(ASSETS).as_posix() for p in ASSETS.rglob("*")
    if p.suffix.lower() in (".gltf", ".glb", ".obj", ".ply", ".stl", ".off")
) if ASSETS.is_dir() else []
GLTF_FILES = [p for p in MESH_FILES if p.lower().endswith((".gltf", ".glb"))]


def pytest_sessionstart(session):
    """The pinned glTF validator and web viewer are installed by the test run itself where node and npm
    are (once)."""
    ensure_validator()
    ensure_viewer()


def ensure_validator() -> str | None:
    """Install tools/validator's pinned gltf-validator (``npm ci``) if it is missing; None when it is
    there, else why not (the validator tests skip with that reason, or fail in CI)."""
    return _npm_ci(VALIDATOR, "gltf-validator", "the glTF validator")


def ensure_mikktspace() -> str | None:
    """Install tools/mikktspace's pinned reference MikkTSpace (the npm build of mikktspace.c), as the
    validator: the oracle of tests/test_tangents.py."""
    return _npm_ci(MIKKTSPACE, "mikktspace", "the MikkTSpace reference")


def ensure_viewer() -> str | None:
    """Install tools/viewer's pinned three.js, puppeteer-core and Chromium (``npm ci``), as the validator."""
    return _npm_ci(VIEWER, "puppeteer-core", "the web viewer check")


def ensure_gltf_transform() -> str | None:
    """Install tools/gltf-transform's pinned glTF-Transform CLI (``npm ci``), as the validator."""
    return _npm_ci(GLTF_TRANSFORM, "@gltf-transform/cli", "the glTF-Transform CLI")


def gltf_transform(*args) -> None:
    """Run the pinned ``gltf-transform`` CLI (e.g. ``gltf_transform("draco", src, out)``); skips (fails in CI)
    where node or the CLI is missing."""
    node = node_for(ensure_gltf_transform(), "gltf-transform")
    cli = GLTF_TRANSFORM / "node_modules" / "@gltf-transform" / "cli" / "bin" / "cli.js"
    run = subprocess.run([node, str(cli), *map(str, args)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]


def _npm_ci(folder: Path, package: str, what: str) -> str | None:
    if (folder / "node_modules" / package).is_dir():
        return None
    npm, node = shutil.which("npm"), shutil.which("node")
    if npm is None or node is None:
        return f"node and npm are not installed: {what} can't run"
    done = subprocess.run([npm, "ci", "--prefix", str(folder), "--no-audit", "--no-fund"], capture_output=True,
                          text=True, timeout=600)
    if done.returncode:
        return f"npm ci --prefix {folder.relative_to(ROOT)} failed: {done.stderr.strip().splitlines()[-1:]}"
    return None


def pytest_terminal_summary(terminalreporter):
    """What skipped, and why, in one line (pytest's own -rs lists every test)."""
    reasons: dict[str, int] = {}
    for report in terminalreporter.stats.get("skipped", []):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        reason = reason.removeprefix("Skipped: ")
        reasons[reason] = reasons.get(reason, 0) + 1
    if reasons:
        terminalreporter.write_line("skipped: " + "; ".join(f"{n} x {why}" for why, n in sorted(reasons.items())))


def asset(name: str) -> Path:
    path = ASSETS / name
    if not path.exists():
        if IN_CI:
            pytest.fail(f"asset {path} missing in CI")
        pytest.skip(f"asset {path} not available")
    return path


def node_for(missing: str | None, what: str) -> str:
    """The node executable for a pinned npm tool (``missing``: its ``ensure_*``'s answer); the test skips
    (fails in CI) where node or the tool is missing, saying ``what`` can't run."""
    node = shutil.which("node")
    if node is None or missing:
        message = f"{what} can't run ({missing})"
        if IN_CI:
            pytest.fail(message)
        pytest.skip(message)
    return node


def validate(*paths: Path) -> list[dict]:
    """Run the official Khronos glTF validator; returns one report per file."""
    node = node_for(ensure_validator(), "gltf-validator")
    out = subprocess.run([node, str(VALIDATOR / "validate.mjs"), *map(str, paths)], capture_output=True,
                         text=True, check=True, timeout=300)
    return json.loads(out.stdout)


def blender() -> str:
    """Blender's path; skips (fails in CI, whose .ci/run installs Debian's package) where it is missing."""
    found = shutil.which("blender")
    if found is None:
        if IN_CI:
            pytest.fail("blender is not installed in CI (.ci/run installs Debian's package)")
        pytest.skip("blender not installed (apt-get install blender python3-numpy)")
    return found


def export_fbx(source: Path, folder: Path) -> tuple[Path, Path]:
    """(FBX, GLB) of ``source`` exported by Blender from one import (tests/blender/export_fbx.py): our own
    FBX test files, and the same geometry as glTF to compare them with (``folder`` must not hold
    ``source``: the GLB takes its name)."""
    fbx, glb = folder / f"{source.stem}.fbx", folder / f"{source.stem}.glb"
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "9", "--python",
                          str(ROOT / "tests" / "blender" / "export_fbx.py"), "--", str(source), str(fbx), str(glb)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and fbx.is_file() and glb.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    return fbx, glb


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


def write_gltf(path, primitives, materials=(), nodes=None, extensions_used=()):
    """A small .glb from plain arrays.

    primitives: one dict per primitive (each its own mesh): vertices (n, 3), faces (f, 3),
                optional normals, uv (n, 2) as TEXCOORD_0, uv1 as TEXCOORD_1, tangents (n, 4), material index.
    materials:  pygltflib.Material objects.
    nodes:      (mesh index, translation) pairs; default one node per mesh at the origin.
    """
    import pygltflib

    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0"))
    blob = bytearray()

    def add(data, target):
        data = np.ascontiguousarray(data)
        kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[1 if data.ndim == 1 else data.shape[1]]
        comp = pygltflib.UNSIGNED_INT if data.dtype.kind == "u" else pygltflib.FLOAT
        while len(blob) % 4:
            blob.append(0)
        gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=data.nbytes,
                                                     target=target))
        blob.extend(data.tobytes())
        acc = pygltflib.Accessor(bufferView=len(gltf.bufferViews) - 1, componentType=comp,
                                 count=len(data), type=kind)
        if kind == "VEC3" and target == pygltflib.ARRAY_BUFFER and comp == pygltflib.FLOAT and np.isfinite(data).all():
            acc.min = data.min(axis=0).tolist()
            acc.max = data.max(axis=0).tolist()
        gltf.accessors.append(acc)
        return len(gltf.accessors) - 1

    for prim in primitives:
        v = np.asarray(prim["vertices"], np.float32)
        attrs = pygltflib.Attributes(POSITION=add(v, pygltflib.ARRAY_BUFFER))
        if prim.get("normals") is not None:
            attrs.NORMAL = add(np.asarray(prim["normals"], np.float32), pygltflib.ARRAY_BUFFER)
        if prim.get("uv") is not None:
            attrs.TEXCOORD_0 = add(np.asarray(prim["uv"], np.float32), pygltflib.ARRAY_BUFFER)
        if prim.get("tangents") is not None:
            attrs.TANGENT = add(np.asarray(prim["tangents"], np.float32), pygltflib.ARRAY_BUFFER)
        if prim.get("uv1") is not None:
            attrs.TEXCOORD_1 = add(np.asarray(prim["uv1"], np.float32), pygltflib.ARRAY_BUFFER)
        indices = add(np.asarray(prim["faces"], np.uint32).ravel(), pygltflib.ELEMENT_ARRAY_BUFFER)
        gltf.meshes.append(pygltflib.Mesh(primitives=[pygltflib.Primitive(
            attributes=attrs, indices=indices, material=prim.get("material"))]))
    gltf.materials = list(materials)
    placed = nodes if nodes is not None else [(i, (0.0, 0.0, 0.0)) for i in range(len(primitives))]
    for mesh, translation in placed:
        gltf.nodes.append(pygltflib.Node(mesh=mesh, translation=list(translation)))
    gltf.scenes = [pygltflib.Scene(nodes=list(range(len(placed))))]
    gltf.scene = 0
    gltf.extensionsUsed = list(extensions_used)
    gltf.buffers = [pygltflib.Buffer(byteLength=len(blob))]
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(path))
    return path


def read_image(path) -> np.ndarray:
    """(H, W, C) float64 pixels of an image file through OpenImageIO (integers scaled to [0, 1])."""
    import OpenImageIO as oiio

    image = oiio.ImageInput.open(str(path))
    assert image is not None, oiio.geterror()
    try:
        pixels = np.asarray(image.read_image(oiio.FLOAT), np.float64)
    finally:
        image.close()
    return pixels if pixels.ndim == 3 else pixels[:, :, None]
