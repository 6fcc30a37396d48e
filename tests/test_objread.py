"""The plain-OBJ reader against its oracle, trimesh: the same scene wherever it reads a file, and trimesh's
own reading wherever it declines."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aobake.io import load
from aobake.io.load import load_scene
from aobake.io.objread import read_plain_obj

from conftest import ASSETS, asset

OBJ_ASSETS = sorted(p.relative_to(ASSETS).as_posix() for p in ASSETS.rglob("*.obj")) if ASSETS.is_dir() else []
PLAIN = {"stanford-bunny.obj", "alligator.obj", "teapot.obj", "ogre.obj", "fandisk.obj", "capsule.obj"}


def through_trimesh(path, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(load, "read_plain_obj", lambda p: None)
        return load_scene(path)


def assert_same_scene(a, b):
    for key in ("vertices", "faces", "normals"):
        assert np.array_equal(getattr(a, key), getattr(b, key), equal_nan=True), key
    assert a.parts == b.parts
    assert (a.uv0 is None) == (b.uv0 is None)
    if a.uv0 is not None:
        assert np.array_equal(a.uv0, b.uv0, equal_nan=True)


@pytest.mark.parametrize("name", OBJ_ASSETS)
def test_every_obj_asset_loads_as_trimesh_loads_it(name, monkeypatch):
    path = asset(name)
    plain = read_plain_obj(path)
    assert (plain is not None) == (path.name in PLAIN)  # the fast path is really taken where it should be
    assert_same_scene(load_scene(path), through_trimesh(path, monkeypatch))


CUBE_V = "".join(f"v {x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1))
CUBE_F = ["1 2 4", "1 4 3", "5 7 8", "5 8 6", "1 5 6", "1 6 2", "3 4 8", "3 8 7", "1 3 7", "1 7 5", "2 6 8", "2 8 4"]


def corners(form):
    """The cube's faces with each corner written in ``form`` (UV and normal indices equal to the position's)."""
    write = {"v": "{0}", "v/t": "{0}/{0}", "v//n": "{0}//{0}", "v/t/n": "{0}/{0}/{0}"}[form]
    return "".join("f " + " ".join(write.format(i) for i in f.split()) + "\n" for f in CUBE_F)


UV = "".join(f"vt {i / 8:.3f} {1 - i / 8:.3f}\n" for i in range(8))
NORMALS = "".join(f"vn {x - 0.5} {y - 0.5} {z - 0.5}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1))

VARIANTS = {  # name -> (text, taken by the fast path)
    "positions": (CUBE_V + corners("v"), True),
    "uv": (CUBE_V + UV + corners("v/t"), True),
    "normals": (CUBE_V + NORMALS + corners("v//n"), True),
    "uv and normals": (CUBE_V + UV + NORMALS + corners("v/t/n"), True),
    "comments, blanks, smoothing": ("# made by hand\n\n" + CUBE_V + "s off\n\n" + corners("v") + "# end\n", True),
    "crlf": ((CUBE_V + corners("v")).replace("\n", "\r\n"), True),
    "trailing spaces, exponents": (CUBE_V.replace("v 1", "v 1e0").replace("\n", "  \n") + corners("v"), True),
    "unused vertices": ("v 9 9 9\n" + CUBE_V + "v 7 7 7\n" + corners("v").replace("f 1 ", "f 2 "), True),
    "no final newline": ((CUBE_V + corners("v")).rstrip("\n"), True),
    "one material": ("mtllib one.mtl\nusemtl red\n" + CUBE_V + corners("v"), True),
    "material library missing": ("mtllib none.mtl\nusemtl red\n" + CUBE_V + corners("v"), True),
    "two materials": ("mtllib two.mtl\n" + CUBE_V + "usemtl red\n" + corners("v")[:60] + "usemtl blue\n"
                      + corners("v")[60:], False),
    "material after faces": (CUBE_V + corners("v")[:60] + "usemtl red\n" + corners("v")[60:], False),
    "objects": ("o a\n" + CUBE_V + corners("v"), False),
    "groups": (CUBE_V + "g a\n" + corners("v"), False),
    "quads": (CUBE_V + "f 1 2 4 3\nf 5 6 8 7\n", False),
    "split indices": (CUBE_V + UV + corners("v/t").replace("1/1 ", "1/2 "), False),
    "negative indices": (CUBE_V + "f -1 -2 -3\n", False),
    "vertex colours": (CUBE_V.replace("\n", " 1 0 0\n") + corners("v"), False),
    "continuation": (CUBE_V + corners("v").replace("f 1 2 4\n", "f 1 2 \\\n4\n"), False),
    "tabs": (CUBE_V.replace("v ", "v\t") + corners("v"), False),
    "inline comment": (CUBE_V + corners("v").replace("f 1 2 4\n", "f 1 2 4 # x\n"), False),
    "normals not referenced": (CUBE_V + NORMALS + corners("v"), False),
    "w coordinate": (CUBE_V.replace("\n", " 1\n") + corners("v"), False),
    "odd number": (CUBE_V.replace("v 1 1 1", "v 1 1 1.2.3") + corners("v"), False),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_generated_variants_load_as_trimesh_loads_them(tmp_path, monkeypatch, name):
    text, taken = VARIANTS[name]
    (tmp_path / "one.mtl").write_text("newmtl red\nKd 1 0 0\n")
    (tmp_path / "two.mtl").write_text("newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\n")
    path = tmp_path / "cube.obj"
    path.write_bytes(text.encode())
    assert (read_plain_obj(path) is not None) == taken
    try:
        expected = through_trimesh(path, monkeypatch)
    except Exception as exc:  # trimesh refuses some of the declined ones: so does the default load
        assert not taken
        with pytest.raises(type(exc)):
            load_scene(path)
        return
    assert_same_scene(load_scene(path), expected)


PLAIN_SEEDS = [(CUBE_V + UV + NORMALS + corners("v/t/n")).encode(), (CUBE_V + corners("v")).encode()]
FUZZ_EXAMPLES = int(os.environ.get("AOBAKE_FUZZ_EXAMPLES", "40"))


@settings(max_examples=4 * FUZZ_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(PLAIN_SEEDS),
       st.lists(st.tuples(st.integers(0, 1 << 20), st.sampled_from(list(b"0123456789" * 3 + b" ./-+eE\nvtnf#\r\t"))),
                min_size=1, max_size=6))
def test_mutated_plain_files_read_as_trimesh_reads_them(tmp_path_factory, monkeypatch, seed, edits):
    """Differential fuzzing: wherever the fast path accepts a mutated plain file, trimesh gives the same."""
    data = bytearray(seed)
    for where, byte in edits:
        data[where % len(data)] = byte
    path = tmp_path_factory.mktemp("objfuzz") / "cube.obj"
    path.write_bytes(bytes(data))
    if read_plain_obj(path) is None:
        return
    try:
        expected = through_trimesh(path, monkeypatch)
    except Exception as exc:
        pytest.fail(f"the fast path read a file trimesh refuses ({type(exc).__name__}: {exc}): {bytes(data)!r}")
    assert_same_scene(load_scene(path), expected)
