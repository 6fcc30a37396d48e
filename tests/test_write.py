"""Writes are atomic: a failure mid-write leaves no partial file, no temporary, and the old output."""

from __future__ import annotations

import os

import numpy as np
import pytest

from aobake.core.errors import OutputError
from aobake.pipeline import bake

from conftest import ROOT, asset

SAMPLE = ROOT / "samples" / "blocks.glb"


def test_failed_rename_leaves_nothing(tmp_path, monkeypatch):
    out = tmp_path / "o.glb"
    out.write_bytes(b"previous")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device", str(dst))

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OutputError, match="No space left"):
        bake(SAMPLE, out)
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.glb"]


def test_failed_write_mid_file(tmp_path, monkeypatch):
    out = tmp_path / "o.gltf"  # several files: .gltf + .bin
    real_fdopen = os.fdopen
    calls = {"n": 0}

    class Failing:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, data):
            calls["n"] += 1
            if calls["n"] == 2:  # the second file fails half-way
                self.fh.write(data[: len(data) // 2])
                raise OSError(5, "I/O error", "disk")
            return self.fh.write(data)

        def flush(self):
            self.fh.flush()

        def fileno(self):
            return self.fh.fileno()

    monkeypatch.setattr(os, "fdopen", lambda fd, mode: Failing(real_fdopen(fd, mode)))
    with pytest.raises(OutputError):
        bake(asset("TestScene.gltf"), out)
    assert list(tmp_path.iterdir()) == []


def test_same_input_same_bytes(tmp_path):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    bake(SAMPLE, a)
    bake(SAMPLE, b)
    assert a.read_bytes() == b.read_bytes()


def test_input_is_never_modified(tmp_path):
    import hashlib

    src = asset("TestScene.gltf")
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in src.parent.glob("TestScene.*")}
    bake(src, tmp_path / "o.gltf")
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in src.parent.glob("TestScene.*")}
    assert before == after


def test_commit_refuses_to_overwrite_protected_inputs(tmp_path):
    from aobake.io.files import commit_files

    src = tmp_path / "in.bin"
    src.write_bytes(b"input")
    with pytest.raises(OutputError, match="overwrite an input file"):
        commit_files({tmp_path / "new.glb": b"x", tmp_path / "." / "in.bin": b"y"}, protected=[src])
    assert src.read_bytes() == b"input"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bin"]


def test_outputs_get_the_usual_permissions(tmp_path):
    """mkstemp makes 0600 files; an output must get 0666 less the umask like any file a tool writes."""
    import os

    from aobake.io.files import commit_files

    old = os.umask(0o022)
    try:
        commit_files({tmp_path / "a.glb": b"x"})
    finally:
        os.umask(old)
    assert (tmp_path / "a.glb").stat().st_mode & 0o777 == 0o644


def test_exr_bytes_are_reproducible():
    """OpenEXR stamps the time into a file's header unless told not to: the same AO gave different EXR
    bytes a second later (found comparing every output before and after issue 16's reshape)."""
    import time

    from aobake.io.image import encode_exr

    values = np.linspace(0, 1, 64 * 32, dtype=np.float32).reshape(32, 64)
    first = encode_exr(values)
    time.sleep(1.1)  # past the header's one-second resolution
    assert encode_exr(values) == first


@pytest.mark.parametrize("texture", [None, 64])
def test_primitives_without_a_material_get_a_plain_dielectric(tmp_path, texture):
    """glTF's default material is metallic 1 (black under a viewer's sky light): an OBJ baked to .glb, and a
    glTF primitive with no material, get one plain white dielectric; a primitive's own material is kept."""
    import pygltflib
    import trimesh

    from conftest import box_mesh, errors_of, validate, write_gltf

    obj = tmp_path / "box.obj"
    box_mesh((0, 0, 0), (1, 1, 1)).export(obj)
    own = pygltflib.Material(name="red", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=[1, 0, 0, 1], metallicFactor=0.5))
    a, b = trimesh.creation.box(), trimesh.creation.icosphere(1)
    b.apply_translation((3, 0, 0))
    gltf = write_gltf(tmp_path / "two.glb", [dict(vertices=a.vertices, faces=a.faces, material=0),
                                            dict(vertices=b.vertices, faces=b.faces)], materials=[own])
    for source, bare in ((obj, 1), (gltf, 1)):
        out = tmp_path / f"{source.stem}_{texture}.glb"
        report = bake(source, out, **({"texture": texture} if texture else {}))
        doc = pygltflib.GLTF2().load(str(out))
        materials = [doc.materials[p.material] for m in doc.meshes for p in m.primitives]
        plain = [m for m in materials if m.name.startswith("aobake plain white")]
        assert len(plain) == bare and all(m.pbrMetallicRoughness.metallicFactor == 0 and
                                          m.pbrMetallicRoughness.roughnessFactor == 1 and
                                          m.pbrMetallicRoughness.baseColorFactor == [1, 1, 1, 1] for m in plain)
        assert any("plain white dielectric" in c for c in report.changes)
        if source == gltf:
            red = [m for m in materials if m.name.startswith("red")]
            assert len(red) == 1 and red[0].pbrMetallicRoughness.metallicFactor == 0.5
        assert errors_of(validate(out)[0]) == set()
