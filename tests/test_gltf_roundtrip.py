"""glTF in -> glTF out: everything the bake does not touch survives, AO reads back, validator is clean."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from aobake.estimators.calcao import calc_ao
from aobake.io.gltf import open_document
from aobake.io.load import load_scene
from aobake.pipeline import resolve_radius
from aobake.sampling.vertices import vertex_samples
from aobake.fields.exact import ExactSdf
from aobake.core.settings import DEFAULTS
from aobake.output.vertex import RAMP_WIDTH, write_output

from conftest import GLTF_FILES, asset, errors_of, validate

UNTOUCHED = ["scene", "scenes", "cameras", "animations", "skins", "textures", "samplers", "extensionsUsed",
             "extensionsRequired", "extras", "extensions"]


def baked(name: str, tmp_path: Path, encoding: str, suffix: str):
    """Bake with the exact SDF (fast on these sizes) and return (scene, ao, output path)."""
    src = asset(name)
    settings = DEFAULTS.replace(encoding=encoding, method="exact")
    scene = load_scene(src)
    samples = vertex_samples(scene)
    radius = resolve_radius(settings, scene)
    ao = calc_ao(ExactSdf(scene.vertices, scene.faces), samples.points, samples.normals, radius,
                 active=samples.active).ao
    out = tmp_path / f"out{suffix}"
    write_output(scene, ao, out, settings, samples.normals)
    return scene, ao, out


def read_back(out: Path, scene, encoding: str) -> np.ndarray:
    """Decode the AO per world vertex from the written file, the way a viewer would find it."""
    doc = open_document(out)
    gltf = doc.gltf
    values = np.full(len(scene.vertices), np.nan)
    for part in scene.parts:
        prim = gltf.meshes[gltf.nodes[part.node].mesh].primitives[part.primitive]
        if encoding == "color":
            got = doc.accessor(prim.attributes.COLOR_0)[:, 0]
            old = getattr(prim.attributes, "COLOR_1", None)
            if old is not None:  # multiplied into an existing colour: divide it back out
                base = doc.accessor(old)[:, 0]
                got = np.where(base > 0, got / np.maximum(base, 1e-9), 1.0)
        elif encoding == "attribute":
            got = doc.accessor(getattr(prim.attributes, "_OCCLUSION"))[:, 0]
        else:
            material = gltf.materials[prim.material]
            k = material.occlusionTexture.texCoord
            u = doc.accessor(getattr(prim.attributes, f"TEXCOORD_{k}"))[:, 0]
            got = np.clip((u * RAMP_WIDTH - 0.5) / (RAMP_WIDTH - 1), 0, 1)  # linear ramp, clamped sampler
        values[part.vertex_offset: part.vertex_offset + part.vertex_count] = got
    return values


@pytest.mark.parametrize("name", GLTF_FILES)
@pytest.mark.parametrize("encoding", ["color", "uv", "attribute"])
def test_roundtrip_keeps_the_document(name, encoding, tmp_path):
    src = asset(name)
    suffix = src.suffix.lower()
    before_hash = hashlib.sha256(src.read_bytes()).hexdigest()
    scene, ao, out = baked(name, tmp_path, encoding, suffix)
    assert hashlib.sha256(src.read_bytes()).hexdigest() == before_hash  # input untouched

    a = json.loads(open_document(src).gltf.gltf_to_json())
    b = json.loads(open_document(out).gltf.gltf_to_json())
    for key in UNTOUCHED:
        if key == "textures" and encoding == "uv":
            assert b[key][: len(a.get(key, []))] == a.get(key, [])
            continue
        if key == "samplers" and encoding == "uv":
            assert b[key][: len(a.get(key, []))] == a.get(key, [])
            continue
        assert b.get(key) == a.get(key), key
    # nodes: identical but for `mesh`, which may point at a per-instance copy
    assert len(a["nodes"]) == len(b["nodes"])
    for na, nb in zip(a["nodes"], b["nodes"]):
        assert {k: v for k, v in na.items() if k != "mesh"} == {k: v for k, v in nb.items() if k != "mesh"}
    # every original accessor decodes to the same values
    da, db = open_document(src), open_document(out)
    for i in range(len(da.gltf.accessors)):
        assert np.array_equal(da.accessor(i), db.accessor(i), equal_nan=True), f"accessor {i}"
    # original meshes keep their names, targets, weights, extras; primitives their attributes
    for ma, mb in zip(a["meshes"], b["meshes"]):
        assert {k: v for k, v in ma.items() if k != "primitives"} == {k: v for k, v in mb.items() if k != "primitives"}
        for pa, pb in zip(ma["primitives"], mb["primitives"]):
            for sem, acc in pa["attributes"].items():
                if sem == "COLOR_0" and encoding == "color":
                    continue
                assert pb["attributes"][sem] == acc
            assert pb.get("indices") == pa.get("indices") and pb.get("targets") == pa.get("targets")
    if encoding != "uv":
        assert b.get("materials") == a.get("materials")
        assert b.get("images") == a.get("images")
    # AO reads back as baked, within 1/255
    got = read_back(out, scene, encoding)
    assert np.nanmax(np.abs(got - ao)) <= 1 / 255 + 1e-6
    # the validator finds no error that the input did not have already
    rin, rout = validate(src, out)
    assert errors_of(rout) <= errors_of(rin), errors_of(rout) - errors_of(rin)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
@pytest.mark.parametrize("name", ["CesiumMilkTruck.glb", "TestScene.gltf", "WaterBottle/PF_WaterBottle_MR.gltf"])
def test_container_conversion_is_valid(name, suffix, tmp_path):
    scene, ao, out = baked(name, tmp_path, "color", suffix)
    rin, rout = validate(asset(name), out)
    assert errors_of(rout) <= errors_of(rin)
    assert rout["issues"]["numErrors"] == rin["issues"]["numErrors"] or not errors_of(rout)
    assert np.nanmax(np.abs(read_back(out, scene, "color") - ao)) <= 1 / 255 + 1e-6


def test_instances_get_their_own_ao(tmp_path):
    scene, ao, out = baked("CesiumMilkTruck.glb", tmp_path, "color", ".glb")
    gltf = pygltflib.GLTF2.load(out)
    wheels = [p for p in scene.parts if p.mesh == 1]
    assert len(wheels) == 2
    meshes = {gltf.nodes[p.node].mesh for p in wheels}
    assert len(meshes) == 2  # one copy for the second instance
    a, b = (ao[p.vertex_offset: p.vertex_offset + p.vertex_count] for p in wheels)
    assert not np.allclose(a, b)  # front and back wheels see different surroundings
    doc = open_document(out)
    p0 = gltf.meshes[gltf.nodes[wheels[0].node].mesh].primitives[0]
    p1 = gltf.meshes[gltf.nodes[wheels[1].node].mesh].primitives[0]
    assert p0.attributes.POSITION == p1.attributes.POSITION  # geometry is shared, not duplicated
    assert np.allclose(doc.accessor(p1.attributes.COLOR_0)[:, 0], b, atol=1e-6)


def test_existing_color_is_kept(tmp_path):
    """A bake's own COLOR_0 is replaced on a re-bake (io.marks: no AO twice); colours the file had are kept
    as COLOR_1 and multiplied, or refused with existing_color "error"."""
    scene, ao, out = baked("CesiumMilkTruck.glb", tmp_path, "color", ".glb")
    scene2 = load_scene(out)
    out2 = tmp_path / "again.glb"
    write_output(scene2, np.full(len(scene2.vertices), 0.5), out2, DEFAULTS)
    prim = open_document(out2).gltf.meshes[0].primitives[0]
    assert getattr(prim.attributes, "COLOR_1", None) is None
    assert np.allclose(open_document(out2).accessor(prim.attributes.COLOR_0), 0.5, atol=1e-6)
    # the file's own colours: the first bake's COLOR_0 with its mark dropped
    doc = open_document(out)
    for mesh in doc.gltf.meshes:
        for primitive in mesh.primitives:
            primitive.extras = {}
    first = doc.accessor(doc.gltf.meshes[0].primitives[0].attributes.COLOR_0)
    from aobake.io.gltf_write import gltf_files
    painted = tmp_path / "painted.glb"
    for path, data in gltf_files(doc, out, painted)[0].items():
        path.write_bytes(data)
    scene3 = load_scene(painted)
    out3 = tmp_path / "painted_ao.glb"
    write_output(scene3, np.full(len(scene3.vertices), 0.5), out3, DEFAULTS)
    doc3 = open_document(out3)
    prim = doc3.gltf.meshes[0].primitives[0]
    assert np.allclose(doc3.accessor(prim.attributes.COLOR_1), first)
    assert np.allclose(doc3.accessor(prim.attributes.COLOR_0), first * 0.5, atol=1e-6)
    from aobake.core.errors import OutputError
    with pytest.raises(OutputError, match="COLOR_0"):
        write_output(scene3, np.ones(len(scene3.vertices)), tmp_path / "x.glb",
                     DEFAULTS.replace(existing_color="error"))
    assert not (tmp_path / "x.glb").exists()


# bunny.ply has vertices no triangle uses: their NORMAL must still be unit
@pytest.mark.parametrize("name", ["stanford-bunny.obj", "soup.stl", "igea.ply", "bunny.ply"])
def test_non_gltf_to_glb_is_valid(name, tmp_path):
    scene, ao, out = baked(name, tmp_path, "uv", ".glb")
    (report,) = validate(out)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    assert np.nanmax(np.abs(read_back(out, load_scene(out), "uv") - ao)) <= 1 / 255 + 1e-6
