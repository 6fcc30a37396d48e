"""FBX input (aobake/io/fbx.py): our own FBX files, exported by Blender from the shared glTF assets
together with a GLB of the same import, must bake as that GLB does; every bake kind works from FBX;
broken files get clear errors."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial import cKDTree

from aobake.core.errors import LoadError
from aobake.core.settings import DEFAULTS
from aobake.io.gltf import open_document
from aobake.io.load import load_scene
from aobake.pipeline import compute_ao
from aobake.tools.cli import main

from conftest import ROOT, asset, errors_of, export_fbx, read_image, validate

pytest.importorskip("assimp_py", reason="the FBX extra is not installed: pip install -e '.[fbx]'")

SOURCES = {"bottle": "WaterBottle/PF_WaterBottle_MR.gltf", "cubes": "deccer-cubes/SM_Deccer_Cubes_Textured_Complex.gltf",
           "truck": "CesiumMilkTruck.glb"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """name -> (FBX, GLB), made once per run."""
    folder = tmp_path_factory.mktemp("fbx")
    made = {}

    def get(name):
        if name not in made:
            made[name] = export_fbx(asset(SOURCES[name]), folder)
        return made[name]
    return get


def matched(a, b):
    """Indices into ``b``'s vertices of each of ``a``'s (same position and normal), and the largest gap."""
    def key(scene):
        return np.column_stack([scene.vertices, np.nan_to_num(scene.normals) * 1e-3])
    gap, index = cKDTree(key(b)).query(key(a))
    return index, gap.max()


def test_fbx_keeps_nodes_instances_uv_sets_and_material_names(exported):
    fbx, glb = exported("truck")
    scene = load_scene(fbx)
    assert scene.format == "fbx" and scene.document is not None
    doc = scene.document
    users: dict[int, int] = {}
    for node in doc.gltf.nodes:
        if node.mesh is not None:
            users[node.mesh] = users.get(node.mesh, 0) + 1
    wheels = [i for i, m in enumerate(doc.gltf.meshes) if m.name == "Wheels"]
    assert len(wheels) == 1 and users[wheels[0]] == 2  # one mesh, instanced by two nodes, as in the glTF
    assert {"truck", "glass", "window_trim"} <= {m.name for m in doc.gltf.materials}
    for mesh in doc.gltf.meshes:
        for prim in mesh.primitives:
            assert prim.attributes.NORMAL is not None and prim.attributes.TEXCOORD_0 is not None
            assert prim.material is not None
    body = [p for p in scene.parts if "Cesium_Milk_Truck" in p.name]
    same = load_scene(glb)
    body_glb = [p for p in same.parts if "Cesium_Milk_Truck" in p.name]
    for a, b in zip(body, body_glb):  # the body in world space, through the node transforms (Y up, metres)
        va = scene.vertices[a.vertex_offset: a.vertex_offset + a.vertex_count]
        vb = same.vertices[b.vertex_offset: b.vertex_offset + b.vertex_count]
        assert np.allclose(va.min(axis=0), vb.min(axis=0), atol=1e-5)
        assert np.allclose(va.max(axis=0), vb.max(axis=0), atol=1e-5)


@pytest.mark.parametrize("name", ["cubes", "bottle"])
def test_fbx_vertex_bake_equals_the_same_geometrys_gltf_bake(exported, name):
    fbx, glb = exported(name)
    a, b = load_scene(fbx), load_scene(glb)
    assert len(a.faces) == len(b.faces) and np.allclose(a.bounds, b.bounds, atol=1e-6)
    index, gap = matched(a, b)
    assert gap < 1e-5
    # the field's answer everywhere (no hidden-sample rays): equal within float rounding (float32 positions)
    field_only = DEFAULTS.replace(hidden_rays=0)
    ao_a, ao_b = compute_ao(a, field_only).vertex_ao, compute_ao(b, field_only).vertex_ao
    assert np.abs(ao_a - ao_b[index]).max() < 1e-5
    assert ao_a.min() < 0.5  # the bake sees real occlusion
    # the default: the hidden samples' rays are drawn from their positions, which differ by that rounding
    # (and a sample on the edge of being hidden may fall either side): equal within their Monte Carlo noise
    ao_a, ao_b = compute_ao(a, DEFAULTS).vertex_ao, compute_ao(b, DEFAULTS).vertex_ao
    assert np.abs(ao_a - ao_b[index]).mean() < 0.01


def test_fbx_maps_only_equal_the_gltf_bakes_maps(exported, tmp_path):
    fbx, glb = exported("bottle")
    runner = CliRunner()
    for src, out in ((fbx, tmp_path / "fbx_ao.png"), (glb, tmp_path / "glb_ao.png")):
        result = runner.invoke(main, ["bake", str(src), str(out), "--texture", "256", "-q"])
        assert result.exit_code == 0, result.output
    a, b = read_image(tmp_path / "fbx_ao.png"), read_image(tmp_path / "glb_ao.png")
    assert a.shape == b.shape and np.abs(a.astype(np.int64) - b.astype(np.int64)).max() <= 1


def test_every_bake_kind_works_from_fbx(exported, tmp_path):
    fbx, _ = exported("truck")
    runner = CliRunner()
    runs = [("v.glb", []), ("t.gltf", ["--texture", "128"]), ("v.ply", []),
            ("map.png", ["--texture", "128", "--uv", "generate"])]
    for name, extra in runs:
        result = runner.invoke(main, ["bake", str(fbx), str(tmp_path / name), "-q"] + extra)
        assert result.exit_code == 0, (name, result.output)
        assert (tmp_path / name).is_file()
    assert (tmp_path / "map_layout.glb").is_file()
    for report in validate(tmp_path / "v.glb", tmp_path / "t.gltf", tmp_path / "map_layout.glb"):
        assert not errors_of(report), report["issues"]["messages"][:5]
    doc = open_document(tmp_path / "t.gltf")
    assert all(m.pbrMetallicRoughness.metallicFactor == 0 for m in doc.gltf.materials)  # renders as AO, not metal
    assert any(m.occlusionTexture is not None for m in doc.gltf.materials)


def test_fbx_vertex_colours_arrive_linear(tmp_path):
    """A vertex bake's COLOR_0 (linear AO) through Blender's FBX export (sRGB bytes) reads back as it was."""
    src = tmp_path / "baked.glb"
    result = CliRunner().invoke(main, ["bake", str(ROOT / "samples" / "blocks.glb"), str(src), "-q"])
    assert result.exit_code == 0, result.output
    (tmp_path / "fbx").mkdir()
    fbx, _ = export_fbx(src, tmp_path / "fbx")
    a, b = load_scene(fbx), load_scene(src)

    def colours(scene):
        doc = scene.document
        return np.concatenate([doc.accessor(doc.gltf.meshes[p.mesh].primitives[p.primitive].attributes.COLOR_0)[:, :3]
                               for p in scene.parts])
    index, gap = matched(a, b)
    assert gap < 1e-5
    assert np.abs(colours(a) - colours(b)[index]).max() < 0.01  # one sRGB byte step at most
    assert colours(b).min() < 0.5  # there is AO in them


@pytest.mark.parametrize("content, problem", [(b"", "empty"), (b"Kaydara FBX Binary  \x00\x1a\x00", "FBX"),
                                              (b"; FBX 7.4.0 project file\nFBXHeaderExtension:  {", "FBX")])
def test_broken_fbx_files_fail_cleanly(tmp_path, content, problem):
    src, out = tmp_path / "broken.fbx", tmp_path / "out.glb"
    src.write_bytes(content)
    result = CliRunner().invoke(main, ["bake", str(src), str(out)])
    assert result.exit_code in (1, 2, 3) and result.output.startswith(f"error: {src}: "), result.output
    assert problem in result.output and "internal error" not in result.output
    assert not out.exists()


def test_truncated_fbx_fails_cleanly(exported, tmp_path):
    fbx, _ = exported("cubes")
    data = fbx.read_bytes()
    for cut in (len(data) // 3, len(data) - 200):  # (the last 7 bytes are a footer Assimp does without)
        src, out = tmp_path / "cut.fbx", tmp_path / "out.glb"
        src.write_bytes(data[:cut])
        result = CliRunner().invoke(main, ["bake", str(src), str(out)])
        assert result.exit_code in (1, 2, 3) and result.output.startswith(f"error: {src}: can't be read as FBX")
        assert not out.exists()


def test_fbx_without_the_extra_names_what_to_install(exported, monkeypatch):
    fbx, _ = exported("cubes")
    monkeypatch.setitem(sys.modules, "assimp_py", None)  # import fails as if not installed
    with pytest.raises(LoadError, match=r"aobake\[fbx\]"):
        load_scene(fbx)


@pytest.mark.parametrize("option", ["FBX_SCALE_NONE", "FBX_SCALE_UNITS", "FBX_SCALE_ALL"])
@pytest.mark.parametrize("name", ["Duck.glb", "CesiumMilkTruck.glb"])
def test_an_fbx_loads_at_the_size_of_its_source_whatever_its_unit(name, option, tmp_path):
    """Blender's FBX export with its defaults writes the unit (UnitScaleFactor 100: centimetres) and leaves
    the geometry in Blender units (FBX_SCALE_NONE); the others bake some or all of the scale in.  Every one
    loads at the size and place of the glTF it came from (Assimp applies the file's unit scale:
    io/fbx.py), so the default export no longer bakes 100 times too large."""
    import subprocess

    from conftest import blender

    source = asset(name)
    fbx = tmp_path / f"{source.stem}_{option}.fbx"
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "9", "--python",
                          str(ROOT / "tests" / "blender" / "export_fbx_as.py"), "--", str(source), str(fbx), option],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and fbx.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    a, b = load_scene(fbx), load_scene(source)
    np.testing.assert_allclose(a.bounds, b.bounds, atol=2e-3 * b.diagonal)
    assert abs(a.diagonal / b.diagonal - 1) < 1e-3
    if name == "Duck.glb":  # a vertex bake's .glb from the FBX: at the glTF's size and place too
        out = tmp_path / "duck_ao.glb"
        result = CliRunner().invoke(main, ["bake", str(fbx), str(out), "-q"])
        assert result.exit_code == 0, result.output
        np.testing.assert_allclose(load_scene(out).bounds, b.bounds, atol=2e-3 * b.diagonal)


@pytest.mark.parametrize("up,forward", [("Y", "-Z"), ("Z", "Y"), ("Z", "-Y"), ("-Y", "Z"), ("X", "Z")])
def test_an_fbx_loads_in_its_sources_orientation_whatever_its_axes(up, forward, tmp_path):
    """Blender's FBX export at five axis settings: the file's GlobalSettings say them (io/fbx_settings.py
    reads them, binary, for ``aobake info``), and every one loads in the orientation and place of the glTF
    it came from (Assimp's importer applies them)."""
    import subprocess

    from aobake.io.fbx_settings import read_settings
    from conftest import blender

    source = asset("Duck.glb")
    fbx = tmp_path / "duck.fbx"
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "9", "--python",
                          str(ROOT / "tests" / "blender" / "export_fbx_as.py"), "--", str(source), str(fbx),
                          "FBX_SCALE_NONE", up, forward], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and fbx.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    settings = read_settings(fbx)
    assert settings.problem is None
    axis, sign = settings.up
    assert "XYZ"[axis] == up[-1] and sign == (-1 if up.startswith("-") else 1)  # the file says what was asked
    a, b = load_scene(fbx), load_scene(source)
    np.testing.assert_allclose(a.bounds, b.bounds, atol=2e-3 * b.diagonal)
    info = CliRunner().invoke(main, ["info", str(fbx)])
    assert info.exit_code == 0 and f"up {'+-'[sign < 0]}{up[-1]}" in info.output


def test_fbx_settings_that_are_missing_or_contradictory_fall_back_with_a_warning(tmp_path):
    from aobake.io.fbx_settings import read_settings

    ascii_fbx = tmp_path / "a.fbx"
    ascii_fbx.write_text('GlobalSettings:  {\n Properties70:  {\n  P: "UpAxis", "int", "Integer", "",2\n'
                         '  P: "FrontAxis", "int", "Integer", "",2\n  P: "UnitScaleFactor", "double", "Number", "",100\n'
                         ' }\n}\n')
    settings = read_settings(ascii_fbx)
    assert "contradictory" in settings.problem and settings.up == (1, 1) and settings.unit_cm == 100
    none = tmp_path / "b.fbx"
    none.write_text("; FBX 7.4.0 project file\n")
    assert "no GlobalSettings" in read_settings(none).problem


def test_a_damaged_fbx_header_gives_defaults_and_a_reason_not_a_hang(tmp_path):
    """Binary records whose end offsets do not move on (or lie past the file) end the read with a problem."""
    import struct

    from aobake.io.fbx_settings import MAGIC, read_settings

    for end in (27, 10 ** 6):  # an end at its own start (the loop would never move on); one past the file
        path = tmp_path / f"bad{end}.fbx"
        path.write_bytes(MAGIC + b"\x1a\x00" + struct.pack("<I", 7400) + struct.pack("<III", end, 0, 0) + b"\x00")
        settings = read_settings(path)
        assert "could not be read" in settings.problem and settings.up == (1, 1)
