"""Compressed glTF in and out: Draco (KHR_draco_mesh_compression) and meshopt (EXT_meshopt_compression)
inputs made by the pinned glTF-Transform CLI (tools/gltf-transform), decoded by aobake, held against the same
file decoded by glTF-Transform's own decoders (``gltf-transform copy``: the reference decoder's arrays, in
the same vertex order); broken compressed data; and ``--compress`` outputs."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pygltflib
import pytest
from click.testing import CliRunner

import aobake
from aobake.core.errors import LoadError
from aobake.io.gltf import open_document
from aobake.io.load import load_scene
from aobake.tools.cli import main
from conftest import asset, blender, errors_of, gltf_transform, validate

STEP = 1 / 255  # one 8-bit step


@pytest.fixture(scope="module")
def compressed(tmp_path_factory):
    """{(asset, codec): (compressed file, the same file decoded by glTF-Transform)}."""
    folder = tmp_path_factory.mktemp("compressed")
    out = {}
    for name in ("CesiumMilkTruck.glb", "WaterBottle/PF_WaterBottle_MR.gltf"):
        source = asset(name)
        for codec in ("draco", "meshopt"):
            stem = f"{source.stem}_{codec}"
            packed, plain = folder / f"{stem}.glb", folder / f"{stem}_plain.glb"
            gltf_transform(codec, source, packed)
            gltf_transform("copy", packed, plain)
            out[(source.name, codec)] = packed, plain
    return out


def _arrays(path):
    scene = load_scene(path)
    uv = [scene.part_texcoords(p, 0) for p in scene.parts if p.texcoords]
    return scene, (scene.vertices, np.nan_to_num(scene.normals), scene.faces, *uv)


@pytest.mark.parametrize("codec", ["draco", "meshopt"])
@pytest.mark.parametrize("name", ["CesiumMilkTruck.glb", "PF_WaterBottle_MR.gltf"])
def test_compressed_input_decodes_as_the_reference_decoder_does(compressed, name, codec):
    packed, plain = compressed[(name, codec)]
    json_of = pygltflib.GLTF2.load(packed)
    assert {"KHR_draco_mesh_compression", "EXT_meshopt_compression"} & set(json_of.extensionsRequired or [])
    ours, mine = _arrays(packed)
    _, reference = _arrays(plain)
    assert ours.document.compression == (codec,)
    info = CliRunner().invoke(main, ["info", str(packed)])
    assert f"geometry:    {codec}-compressed" in info.output, info.output
    assert len(mine) == len(reference)
    for k, (a, b) in enumerate(zip(mine, reference)):
        # the same codec's values through the same accessors: equal up to float32 rounding, but for normals:
        # the meshopt binding (meshoptimizer 1.3) and glTF-Transform's bundled decoder round a few 8-bit
        # octahedral normals one step apart (5 of the truck's 1,856): 1/127 in a component
        np.testing.assert_allclose(a, b, rtol=0, atol=0.012 if k == 1 else 1e-6)
    # the same arrays, so the same AO: per vertex, within one 8-bit step (they are the same bake) where the
    # field answers; a hidden sample's rays turn with its normal, which the meshopt decoders may round one
    # octahedral step apart: there, within the rays' noise
    a, b = aobake.compute_ao(packed, hidden_rays=0), aobake.compute_ao(plain, hidden_rays=0)
    assert np.abs(a.vertex_ao - b.vertex_ao).max() <= STEP
    a, b = aobake.compute_ao(packed), aobake.compute_ao(plain)
    gap = np.abs(a.vertex_ao - b.vertex_ao)
    assert (gap > STEP).mean() < 0.01 and gap.mean() < STEP / 4


def test_compressed_duck_bakes_as_its_source(tmp_path):
    """The Duck through glTF-Transform's Draco and meshopt against the uncompressed source, per surface point
    (each vertex matched to the source's at the same position and normal).  Both quantise (Draco's
    positions to 14 bits of the bounding box, 0.1 mm on this 1.7 m duck, normals to 10 bits; meshopt through
    KHR_mesh_quantization, normals to 8 bits, about 0.5 degree) and reorder the vertices, which reseeds the
    rays of the few samples the field can't see (``--hidden-rays``, 64 rays: 1/64 steps).  So the bound is
    one 8-bit step on the mean and the median, and 0.15 anywhere: a 64-ray estimate's noise is up to 0.0625
    (one standard deviation at AO 0.5), and two estimates differ by up to about twice that (measured: means
    0.002 and 0.003, worst 0.11)."""
    from scipy.spatial import cKDTree

    source = asset("Duck.glb")
    base = aobake.compute_ao(source)
    key = np.hstack([base.scene.vertices / base.scene.diagonal, np.nan_to_num(base.scene.normals) * 0.01])
    for codec in ("draco", "meshopt"):
        packed = tmp_path / f"duck_{codec}.glb"
        gltf_transform(codec, source, packed)
        baked = aobake.compute_ao(packed)
        scene = baked.scene
        _, match = cKDTree(key).query(np.hstack([scene.vertices / scene.diagonal, np.nan_to_num(scene.normals) * 0.01]))
        diff = np.abs(baked.vertex_ao - base.vertex_ao[match])[scene.used]
        assert np.mean(diff) <= STEP and np.median(diff) <= STEP and diff.max() <= 0.15, codec


def _broken(packed, tmp_path, edit):
    """A copy of the GLB ``packed`` with ``edit(gltf json, blob) -> blob`` applied to its two chunks (by hand:
    pygltflib's save merges a meshopt fallback buffer into the binary chunk)."""
    raw = packed.read_bytes()
    length = int.from_bytes(raw[12:16], "little")
    gltf = json.loads(raw[20: 20 + length])
    blob = bytearray(raw[20 + length + 8:])
    blob = edit(gltf, blob)
    text = json.dumps(gltf).encode()
    text += b" " * ((-len(text)) % 4)
    blob += b"\0" * ((-len(blob)) % 4)
    body = len(text).to_bytes(4, "little") + b"JSON" + text + len(blob).to_bytes(4, "little") + b"BIN\0" + blob
    out = tmp_path / f"broken_{packed.stem}.glb"
    out.write_bytes(b"glTF" + (2).to_bytes(4, "little") + (12 + len(body)).to_bytes(4, "little") + body)
    return out


def _draco_view(gltf):
    return gltf["bufferViews"][gltf["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
                               ["bufferView"]]


def _meshopt_view(gltf):
    return next(v["extensions"]["EXT_meshopt_compression"] for v in gltf["bufferViews"]
                if v.get("extensions", {}).get("EXT_meshopt_compression", {}).get("count", 0) > 1000)


def _scramble(view_of):
    def edit(gltf, blob):
        v = view_of(gltf)
        start, length = v.get("byteOffset", 0), v["byteLength"]
        blob[start + 1: start + length] = b"\xff" * (length - 1)  # its first byte kept, the rest garbage
        return blob
    return edit


def _truncate(view_of):
    def edit(gltf, blob):
        view_of(gltf)["byteLength"] //= 3
        return blob
    return edit


def _miscount(gltf, blob):
    gltf["accessors"][gltf["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["count"] += 7
    return blob


@pytest.mark.parametrize("codec,edit,message", [
    ("draco", _scramble(_draco_view), "Draco data can't be decoded"),
    ("draco", _truncate(_draco_view), "Draco data can't be decoded"),
    ("draco", _miscount, "but its accessor declares"),
    ("meshopt", _scramble(_meshopt_view), "can't be decoded"),
    ("meshopt", _truncate(_meshopt_view), "can't be decoded"),
    ("meshopt", _miscount, "outside its bufferView"),
])
def test_broken_compressed_data_is_a_clear_error_and_no_output(compressed, tmp_path, codec, edit, message):
    broken = _broken(compressed[("CesiumMilkTruck.glb", codec)][0], tmp_path, edit)
    with pytest.raises(LoadError, match=message):
        load_scene(broken)
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["bake", str(broken), str(out)])
    assert result.exit_code == 3 and message.split()[0] in result.output, result.output
    assert not out.exists() and not list(tmp_path.glob("out*"))


def _read_ao(path):
    """(compression, COLOR_0 of every primitive, decoded) of a vertex-baked output."""
    doc = open_document(path)
    return doc.compression, [doc.accessor(p.attributes.COLOR_0) for m in doc.gltf.meshes for p in m.primitives]


@pytest.fixture(scope="module")
def duck_inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("duck")
    out = {"none": asset("Duck.glb")}
    for codec in ("draco", "meshopt"):
        out[codec] = folder / f"duck_{codec}.glb"
        gltf_transform(codec, out["none"], out[codec])
    return out


@pytest.mark.parametrize("codec", ["draco", "meshopt"])
def test_the_output_keeps_the_inputs_compression(duck_inputs, tmp_path, codec):
    """A Draco input gives a Draco output and meshopt a meshopt one (``--compress auto``); ``--compress none``
    writes plain glTF; both validator-clean, with the same AO read back (Draco's AO is a lossless attribute,
    meshopt is lossless)."""
    kept, plain = tmp_path / "kept.glb", tmp_path / "plain.glb"
    aobake.bake(duck_inputs[codec], kept)
    aobake.bake(duck_inputs[codec], plain, compress="none")
    required = {"draco": "KHR_draco_mesh_compression", "meshopt": "EXT_meshopt_compression"}[codec]
    assert required in pygltflib.GLTF2.load(kept).extensionsRequired
    assert required not in (pygltflib.GLTF2.load(plain).extensionsRequired or [])
    for report in validate(kept, plain):
        assert errors_of(report) == set(), report["uri"]
    (was, ours), (none, theirs) = _read_ao(kept), _read_ao(plain)
    assert was == (codec,) and none == ()
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("codec", ["draco", "meshopt"])
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_compress_writes_what_it_names(tmp_path, codec, suffix):
    """``--compress`` on an uncompressed input, vertex and texture bakes, GLB and .gltf (a meshopt fallback
    buffer gets no file): validator-clean, the AO as the plain output's, and smaller."""
    source = asset("Duck.glb")
    for texture in (None, 64):
        packed, plain = tmp_path / f"c{texture}{suffix}", tmp_path / f"p{texture}{suffix}"
        result = CliRunner().invoke(main, ["bake", str(source), str(packed), "--compress", codec,
                                           *(["--texture", str(texture)] if texture else [])])
        assert result.exit_code == 0, result.output
        aobake.bake(source, plain, texture=texture)
        for report in validate(packed, plain):
            assert errors_of(report) == set(), report["uri"]
        assert open_document(packed).compression == (codec,)
        size = {p: sum(f.stat().st_size for f in tmp_path.glob(p.stem + "*") if f.suffix in (".glb", ".gltf", ".bin"))
                for p in (packed, plain)}
        assert size[packed] < size[plain]
        if texture is None:
            for a, b in zip(_read_ao(packed)[1], _read_ao(plain)[1], strict=True):
                np.testing.assert_array_equal(a, b)


def test_blender_imports_a_draco_output_and_finds_the_ao(tmp_path):
    """Blender's glTF importer decodes Draco through the library Blender ships (libextern_draco); Debian's
    Blender 3.4 package leaves it out, and then the test says so and skips.  (No Blender importer decodes
    meshopt: docs/compressed.md.)"""
    from test_viewers import SCRIPT

    out = tmp_path / "duck.glb"
    aobake.bake(asset("Duck.glb"), out, compress="draco")
    found_json = tmp_path / "found.json"
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "9", "--python", str(SCRIPT),
                          "--", str(out), str(found_json)], capture_output=True, text=True, timeout=300)
    if "libextern_draco" in run.stdout + run.stderr:
        pytest.skip("this Blender has no Draco library (libextern_draco.so): Debian's package leaves it out")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    meshes = json.loads(found_json.read_text())["meshes"]
    assert meshes and all(m["colors"] for m in meshes.values())


def _image_bytes(path):
    doc = open_document(path)
    out = []
    for image in doc.gltf.images:
        view = doc.gltf.bufferViews[image.bufferView]
        out.append((image.mimeType, doc.buffers[view.buffer][view.byteOffset or 0:][:view.byteLength]))
    return out


def test_webp_and_ktx2_textures_are_kept_byte_for_byte(tmp_path):
    """EXT_texture_webp (glTF-Transform's ``webp``) and KHR_texture_basisu (a KTX2 image: here the Duck's
    texture bytes relabelled, as the bake never decodes them) come through a Draco-compressed texture bake
    byte for byte, and the AO map is added beside them."""
    webp, draco = tmp_path / "webp.glb", tmp_path / "webp_draco.glb"
    gltf_transform("webp", asset("Duck.glb"), webp)
    gltf_transform("draco", webp, draco)
    ktx2 = tmp_path / "ktx2.glb"
    gltf = pygltflib.GLTF2.load(asset("Duck.glb"))
    gltf.images[0].mimeType = "image/ktx2"
    source = gltf.textures[0].source
    gltf.textures[0].source = None
    gltf.textures[0].extensions = {"KHR_texture_basisu": {"source": source}}
    gltf.extensionsUsed = [*(gltf.extensionsUsed or []), "KHR_texture_basisu"]
    gltf.extensionsRequired = ["KHR_texture_basisu"]
    gltf.save_binary(str(ktx2))
    for source in (draco, ktx2):
        before = _image_bytes(source)
        out = tmp_path / f"{source.stem}_ao.glb"
        aobake.bake(source, out, texture=64)
        after = _image_bytes(out)
        assert after[:len(before)] == before and len(after) == len(before) + 1, source.name
        assert after[-1][0] == "image/png"


def _rich(path):
    """An icosphere carrying every kind of attribute (two UV sets, normalized 8-bit colours, joints and
    weights, a custom ``_FOO``) and a morph target."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(mesh.vertices, np.float32)
    n, rng = len(v), np.random.default_rng(1)
    gltf, blob = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0")), bytearray()

    def add(data, target, normalized=None):
        data = np.ascontiguousarray(data)
        kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[1 if data.ndim == 1 else data.shape[1]]
        blob.extend(b"\0" * ((-len(blob)) % 4))
        gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=data.nbytes,
                                                     target=target))
        blob.extend(data.tobytes())
        acc = pygltflib.Accessor(bufferView=len(gltf.bufferViews) - 1, count=len(data), type=kind,
                                 normalized=normalized, componentType={"float32": 5126, "uint32": 5125,
                                                                       "uint8": 5121}[data.dtype.name])
        if target == 34962 and kind == "VEC3":
            acc.min, acc.max = data.min(0).tolist(), data.max(0).tolist()
        gltf.accessors.append(acc)
        return len(gltf.accessors) - 1

    attrs = pygltflib.Attributes(
        POSITION=add(v, 34962), NORMAL=add(v / np.linalg.norm(v, axis=1, keepdims=True), 34962),
        TEXCOORD_0=add(rng.random((n, 2), np.float32), 34962), TEXCOORD_1=add(rng.random((n, 2), np.float32), 34962),
        COLOR_0=add(rng.integers(0, 256, (n, 4)).astype(np.uint8), 34962, normalized=True),
        JOINTS_0=add(rng.integers(0, 2, (n, 4)).astype(np.uint8), 34962),
        WEIGHTS_0=add(np.tile(np.float32([1, 0, 0, 0]), (n, 1)), 34962))
    attrs._FOO = add(rng.random(n, np.float32), 34962)
    target = {"POSITION": add((v * 0.1).astype(np.float32), 34962)}
    gltf.meshes.append(pygltflib.Mesh(weights=[0.5], primitives=[pygltflib.Primitive(
        attributes=attrs, indices=add(np.asarray(mesh.faces, np.uint32).ravel(), 34963), targets=[target])]))
    gltf.nodes.append(pygltflib.Node(mesh=0))
    gltf.scenes, gltf.scene = [pygltflib.Scene(nodes=[0])], 0
    gltf.buffers = [pygltflib.Buffer(byteLength=len(blob))]
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(path))
    return path


@pytest.mark.parametrize("codec", ["draco", "meshopt"])
def test_every_attribute_and_morph_target_decodes(tmp_path, codec):
    """Both codecs over a primitive with every kind of attribute and a morph target: each accessor (the
    target's too) decodes to glTF-Transform's own decoding of the same file, and the bake's output keeps them
    all (read back through the same codec: ``--compress auto``)."""
    packed, plain = tmp_path / f"rich_{codec}.glb", tmp_path / f"rich_{codec}_plain.glb"
    gltf_transform(codec, _rich(tmp_path / "rich.glb"), packed)
    gltf_transform("copy", packed, plain)
    out = tmp_path / "out.glb"
    aobake.bake(packed, out)
    ours, theirs, baked = open_document(packed), open_document(plain), open_document(out)
    prims = [d.gltf.meshes[0].primitives[0] for d in (ours, theirs, baked)]
    names = [k for k, v in vars(prims[1].attributes).items() if isinstance(v, int)]
    assert {"TEXCOORD_1", "COLOR_0", "JOINTS_0", "WEIGHTS_0", "_FOO"} <= set(names)
    for name in names:
        a, b, c = (d.accessor(getattr(p.attributes, name), raw=True) for d, p in zip((ours, theirs, baked), prims))
        np.testing.assert_array_equal(a, b, err_msg=name)
        if name != "COLOR_0":  # (the bake's: the AO multiplied in, the original kept in COLOR_1)
            np.testing.assert_array_equal(c, b, err_msg=name)  # (draco's lossless generic attributes, meshopt)
    for d, p in zip((ours, baked), (prims[0], prims[2])):
        np.testing.assert_array_equal(d.accessor(p.targets[0]["POSITION"]),
                                      theirs.accessor(prims[1].targets[0]["POSITION"]))
    assert baked.compression == (codec,) and errors_of(validate(out)[0]) == set()


def test_compress_needs_a_gltf_output(tmp_path):
    out = tmp_path / "ao.png"
    result = CliRunner().invoke(main, ["bake", str(asset("Duck.glb")), str(out), "--texture", "32",
                                       "--compress", "draco"])
    assert result.exit_code == 1 and "--compress draco compresses a glTF's geometry" in result.output
    assert not out.exists()


def test_a_quantised_meshopt_input_recompressed_with_draco(duck_inputs, tmp_path):
    """glTF-Transform's meshopt quantises (KHR_mesh_quantization: int16 positions, int8 normals); Draco's
    generic attributes take no signed integers, so those accessors become float ones in the bitstream: every
    primitive compressed, nothing said, validator-clean, the AO as the plain output's."""
    packed, plain = tmp_path / "d.glb", tmp_path / "p.glb"
    report = aobake.bake(duck_inputs["meshopt"], packed, compress="draco")
    aobake.bake(duck_inputs["meshopt"], plain, compress="none")
    assert not [w for w in report.warnings if "uncompressed" in w], report.warnings
    gltf = pygltflib.GLTF2.load(packed)
    assert all("KHR_draco_mesh_compression" in p.extensions for m in gltf.meshes for p in m.primitives)
    assert errors_of(validate(packed)[0]) == set()
    for a, b in zip(_read_ao(packed)[1], _read_ao(plain)[1], strict=True):
        np.testing.assert_array_equal(a, b)


def test_what_draco_cant_hold_is_written_plain_and_said_once(tmp_path):
    """A non-indexed primitive beside an indexed one: ``--compress draco`` compresses the one it can and says,
    on one line, that the other is plain; the output validator-clean."""
    from conftest import box_mesh, write_gltf

    boxes = [box_mesh((0, 0, 0), (1, 1, 1)), box_mesh((1.2, 0, 0), (2, 1, 1))]
    source = write_gltf(tmp_path / "two.glb", [{"vertices": b.vertices, "faces": b.faces} for b in boxes])
    gltf = pygltflib.GLTF2.load(source)
    gltf.meshes[1].primitives[0].indices = None  # (its index accessor left unused: fine for this test)
    flat = boxes[1].vertices[boxes[1].faces.ravel()].astype(np.float32)
    blob = bytearray(gltf.binary_blob())
    gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=flat.nbytes,
                                                 target=34962))
    blob.extend(flat.tobytes())
    gltf.accessors.append(pygltflib.Accessor(bufferView=len(gltf.bufferViews) - 1, componentType=5126,
                                             count=len(flat), type="VEC3", min=flat.min(0).tolist(),
                                             max=flat.max(0).tolist()))
    gltf.meshes[1].primitives[0].attributes.POSITION = len(gltf.accessors) - 1
    gltf.buffers[0].byteLength = len(blob)
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(source))
    out = tmp_path / "out.glb"
    report = aobake.bake(source, out, compress="draco")
    said = [w for w in report.warnings if "written uncompressed" in w]
    assert len(said) == 1 and "1 primitive(s)" in said[0], report.warnings
    written = pygltflib.GLTF2.load(out)
    assert ["KHR_draco_mesh_compression" in (m.primitives[0].extensions or {}) for m in written.meshes] == [True, False]
    assert {code for code, _ in errors_of(validate(out)[0])} == set()
