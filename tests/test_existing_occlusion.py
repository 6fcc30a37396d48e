"""--existing-occlusion multiply|replace|keep|error: a material's own occlusion map (an artist's AO)
against the baked AO.  Oracle: the same bake with ``replace`` (the baked AO alone) times the artist's map,
known texel by texel."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
from click.testing import CliRunner

import aobake

from aobake.io.gltf import open_document
from aobake.io.gltf_write import gltf_files
from aobake.io.image import decode_native, encode_png, image_bytes
from aobake.tools.cli import main

from conftest import errors_of, validate, write_gltf

SIZE = 64


def corner(tmp_path, artist: np.ndarray, strength: float = 1.0, texcoord: int = 0):
    """A floor meeting a wall (AO darkens along the join), UVs side by side in TEXCOORD_0 (floor left, wall
    right; TEXCOORD_1 the same), with ``artist`` (H, W, 3) uint8 as the material's occlusion map."""
    floor = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], float)
    wall = np.array([[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0]], float)
    quad = np.array([[0, 2, 1], [0, 3, 2]])
    uv_floor = np.array([[0.02, 0.02], [0.48, 0.02], [0.48, 0.98], [0.02, 0.98]])
    uv_wall = uv_floor + [0.5, 0]
    prim = dict(vertices=np.vstack([floor, wall]), faces=np.vstack([quad, quad[:, ::-1] + 4]),
                normals=np.array([[0, 1, 0]] * 4 + [[1, 0, 0]] * 4, float), uv=np.vstack([uv_floor, uv_wall]),
                uv1=np.vstack([uv_floor, uv_wall]), material=0)
    plain = tmp_path / "plain.glb"
    write_gltf(plain, [prim], materials=[pygltflib.Material(name="painted", doubleSided=True)])
    doc = open_document(plain)
    view = doc.add_buffer_view(encode_png(artist.astype(np.float64) / 255, 8))
    doc.gltf.images.append(pygltflib.Image(bufferView=view, mimeType="image/png"))
    doc.gltf.textures.append(pygltflib.Texture(source=0))
    doc.gltf.materials[0].occlusionTexture = pygltflib.OcclusionTextureInfo(index=0, texCoord=texcoord,
                                                                            strength=strength)
    src = tmp_path / "corner.glb"
    files, _ = gltf_files(doc, plain, src)
    for path, data in files.items():
        path.write_bytes(data)
    return src


def baked(src, out, *flags):
    result = CliRunner().invoke(main, ["bake", str(src), str(out), "--texture", str(SIZE), "-q", *flags])
    assert result.exit_code == 0, result.output
    doc = open_document(out)
    info = doc.gltf.materials[0].occlusionTexture
    return doc, info, decode_native(image_bytes(doc, info.index)[0])


def orm(value: float) -> np.ndarray:
    rng = np.random.default_rng(5)
    pixels = rng.integers(0, 256, (SIZE, SIZE, 3)).astype(np.uint8)
    pixels[:, :, 0] = round(value * 255)
    return pixels


def test_multiply_on_the_maps_own_uvs_writes_r_of_a_copy(tmp_path):
    artist = orm(0.5)
    src = corner(tmp_path, artist)
    _, _, alone = baked(src, tmp_path / "r.glb", "--existing-occlusion", "replace")
    doc, info, product = baked(src, tmp_path / "m.glb")  # multiply is the default
    assert (product[:, :, 1:] == artist[:, :, 1:]).all()  # roughness and metallic bit for bit
    expected = np.rint(0.5 * alone[:, :, 0].astype(np.float64))
    assert np.abs(product[:, :, 0] - expected).max() <= 1  # one 8-bit step of rounding
    assert alone[:, :, 0].min() < 200 < alone[:, :, 0].max()  # the join is darker: there is AO to multiply
    assert info.texCoord == 0 and (info.strength or 1.0) == 1.0
    assert not errors_of(validate(tmp_path / "m.glb")[0])


def test_the_maps_own_texels_are_taken_as_the_bilinear_read_there_gives(tmp_path, monkeypatch):
    """On the artist's own UV set at its size, ``multiply`` takes each texel as it is (``own_texels``):
    the same bytes as reading it through the artist's interpolated UVs, on a map of noise (every texel its
    own value, so a read one texel off would show)."""
    from aobake.output import existing

    artist = np.random.default_rng(7).integers(0, 256, (SIZE, SIZE, 3)).astype(np.uint8)
    src = corner(tmp_path, artist, strength=0.7)
    _, _, taken = baked(src, tmp_path / "own.glb")
    monkeypatch.setattr(existing, "own_texels", lambda *args: False)
    _, _, read = baked(src, tmp_path / "read.glb")
    assert (taken[:, :, 1:] == artist[:, :, 1:]).all()
    assert np.array_equal(taken, read)


def test_the_water_bottles_own_orm_taken_as_it_is_gives_the_bilinear_reads_bytes(tmp_path, monkeypatch):
    """A real prop (the water bottle's own ORM on its own UVs, 2048^2, baked at its size): the ORM copy taking
    each texel as it is holds the very pixels the interpolated UVs' bilinear read gives."""
    from conftest import asset
    from aobake.output import existing

    src = asset("WaterBottle/PF_WaterBottle_MR.gltf")
    aobake.bake(src, tmp_path / "own.gltf", texture=2048)
    monkeypatch.setattr(existing, "own_texels", lambda *args: False)
    aobake.bake(src, tmp_path / "read.gltf", texture=2048)
    pixels = []
    for name in ("own.gltf", "read.gltf"):
        doc = open_document(tmp_path / name)
        info = doc.gltf.materials[0].occlusionTexture
        pixels.append(decode_native(image_bytes(doc, info.index)[0]))
    assert pixels[0].shape == (2048, 2048, 3) and np.array_equal(pixels[0], pixels[1])


@pytest.mark.parametrize("strength", [1.0, 0.5])
def test_multiply_onto_another_size_applies_the_strength(tmp_path, strength):
    src = corner(tmp_path, orm(0.2)[::2, ::2].copy(), strength=strength)  # 32^2, baked at 64^2
    _, _, alone = baked(src, tmp_path / "r.glb", "--existing-occlusion", "replace")
    _, _, product = baked(src, tmp_path / "m.glb")
    assert product.shape[2] == 1 or (product[:, :, 0] == product[:, :, 1]).all()  # an AO image of its own
    artist = 1 + strength * (round(0.2 * 255) / 255 - 1)
    assert np.abs(product[:, :, 0] - np.rint(artist * alone[:, :, 0])).max() <= 1


def test_multiply_resamples_the_artists_map_onto_a_generated_layout(tmp_path):
    """The artist's map is 1 on the floor's half of the UVs and 0.25 on the wall's: on a new layout, every
    texel of the product is the baked AO times one of the two, and both occur."""
    artist = np.zeros((SIZE, SIZE, 3), np.uint8)
    artist[:, : SIZE // 2, 0] = 255
    artist[:, SIZE // 2:, 0] = 64
    src = corner(tmp_path, artist, texcoord=1)
    _, _, alone = baked(src, tmp_path / "r.glb", "--existing-occlusion", "replace", "--uv", "generate")
    doc, info, product = baked(src, tmp_path / "m.glb", "--uv", "generate")
    assert info.texCoord == 2  # the generated layout's set, after the model's two
    a, p = alone[:, :, 0].astype(np.float64), product[:, :, 0].astype(np.float64)
    lit = a > 40
    ratio = p[lit] / a[lit]
    near_one, near_quarter = np.abs(ratio - 1) < 0.05, np.abs(ratio - 64 / 255) < 0.05
    assert (near_one | near_quarter).mean() > 0.97
    assert near_one.mean() > 0.2 and near_quarter.mean() > 0.2


def test_keep_leaves_the_material_unbaked_and_error_refuses(tmp_path):
    artist = orm(0.5)
    src = corner(tmp_path, artist)
    doc, info, kept = baked(src, tmp_path / "k.glb", "--existing-occlusion", "keep")
    assert (kept == artist).all() and len(doc.gltf.images) == 1
    out = tmp_path / "e.glb"
    result = CliRunner().invoke(main, ["bake", str(src), str(out), "--texture", "64", "--existing-occlusion",
                                       "error"])
    assert result.exit_code == 2 and "already has an occlusion map" in result.output
    assert not out.exists()


def test_existing_occlusion_is_a_texture_bake_flag(tmp_path):
    src = corner(tmp_path, orm(0.5))
    result = CliRunner().invoke(main, ["bake", str(src), str(tmp_path / "v.glb"), "--existing-occlusion", "keep"])
    assert result.exit_code == 2 and "--texture" in result.output


# -- no AO twice: a re-bake replaces aobake's own AO (io.marks) -------------------------------------------

def _read_ao(doc, material=0):
    info = doc.gltf.materials[material].occlusionTexture
    return decode_native(image_bytes(doc, info.index)[0])[:, :, 0].astype(np.int64)


def test_a_rebake_of_its_own_texture_output_gives_the_first_bakes_ao_again(tmp_path):
    """Baked twice (the second from the first's output): the same AO, not its square; the first output's
    occlusionTexture is marked as aobake's, and the re-bake says it replaced it."""
    src = corner(tmp_path, orm(0.5))
    first, _, _ = baked(src, tmp_path / "r1.glb", "--existing-occlusion", "replace")
    assert first.gltf.materials[0].occlusionTexture.extras["aobake"] == {"occlusion": "baked"}
    report = aobake.bake(tmp_path / "r1.glb", tmp_path / "r2.glb", texture=SIZE)
    assert any("earlier aobake bake replaced" in c for c in report.changes)
    assert not any("multiplied by the baked AO" in line for line in report.changes + report.warnings)
    a, b = _read_ao(first), _read_ao(open_document(tmp_path / "r2.glb"))
    assert a.min() < 200  # there is AO to compound
    assert np.abs(a - b).max() <= 1
    assert not errors_of(validate(tmp_path / "r2.glb")[0])


def test_a_rebake_multiplies_the_artists_map_again_never_the_first_product(tmp_path):
    """The first bake multiplied into the artist's ORM; baking its output again multiplies the artist's
    original (kept in the file, named by the mark), so the product is the first bake's, not darker."""
    artist = orm(0.5)
    src = corner(tmp_path, artist)
    first, info, product = baked(src, tmp_path / "m1.glb")
    mark = info.extras["aobake"]
    assert mark["occlusion"] == "multiplied" and mark["artist"]["texCoord"] == 0
    original = decode_native(image_bytes(first, mark["artist"]["index"])[0])
    assert (original == artist).all()
    second, _, again = baked(tmp_path / "m1.glb", tmp_path / "m2.glb")
    assert np.abs(again[:, :, 0].astype(np.int64) - product[:, :, 0]).max() <= 1
    assert (again[:, :, 1:] == artist[:, :, 1:]).all()
    assert second.gltf.materials[0].occlusionTexture.extras["aobake"]["artist"]["index"] == mark["artist"]["index"]


def test_every_multiply_says_so_on_stderr(tmp_path):
    src = corner(tmp_path, orm(0.5))
    result = CliRunner().invoke(main, ["bake", str(src), str(tmp_path / "m.glb"),
                                       "--texture", str(SIZE)])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.stderr.splitlines() if "multiplied" in line]
    assert len(lines) == 1 and "painted" in lines[0] and "--existing-occlusion replace" in lines[0]


@pytest.mark.parametrize("flags", [[], ["--existing-color", "multiply"]])
def test_a_rebake_of_its_own_vertex_colours_gives_the_first_bakes_ao_again(tmp_path, flags):
    """Vertex AO in COLOR_0, baked twice: the same colours (a file without colours: AO alone; one with
    colours of its own: those times AO, the originals kept once, in COLOR_1)."""
    src = corner(tmp_path, orm(1.0))
    if flags:  # give the model colours of its own
        doc = open_document(src)
        prim = doc.gltf.meshes[0].primitives[0]
        colours = np.tile([0.8, 0.5, 0.25, 1.0], (8, 1)).astype(np.float32)
        prim.attributes.COLOR_0 = doc.add_accessor(colours)
        files, _ = gltf_files(doc, src, tmp_path / "coloured.glb")
        for path, data in files.items():
            path.write_bytes(data)
        src = tmp_path / "coloured.glb"
    outs = [tmp_path / "v1.glb", tmp_path / "v2.glb"]
    for a, b in ((src, outs[0]), (outs[0], outs[1])):
        result = CliRunner().invoke(main, ["bake", str(a), str(b), "-q", *flags])
        assert result.exit_code == 0, result.output
    first, second = (open_document(p) for p in outs)
    p1, p2 = (d.gltf.meshes[0].primitives[0] for d in (first, second))
    c1, c2 = first.accessor(p1.attributes.COLOR_0), second.accessor(p2.attributes.COLOR_0)
    assert c1[:, 0].min() < 0.6  # there is AO to compound
    np.testing.assert_allclose(c2, c1, atol=1e-6)
    if flags:
        assert p2.attributes.COLOR_1 is not None and getattr(p2.attributes, "COLOR_2", None) is None
        np.testing.assert_allclose(second.accessor(p2.attributes.COLOR_1)[:, :3], [[0.8, 0.5, 0.25]] * 8, atol=1e-6)


def test_a_texture_bake_of_a_vertex_bake_and_back_leave_one_ao(tmp_path):
    """Vertex AO then an AO map: COLOR_0 (aobake's) is dropped; an AO map then vertex AO: the map
    (aobake's) is unwired, and the artist's map behind it comes back."""
    artist = orm(0.5)
    src = corner(tmp_path, artist)
    for a, b, flags in ((src, "v.glb", []), ("v.glb", "t.glb", ["--texture", str(SIZE)]), ("t.glb", "v2.glb", [])):
        result = CliRunner().invoke(main, ["bake", str(tmp_path / a), str(tmp_path / b), "-q", *flags])
        assert result.exit_code == 0, result.output
    vertex, texture, back = (open_document(tmp_path / n) for n in ("v.glb", "t.glb", "v2.glb"))
    assert vertex.gltf.meshes[0].primitives[0].attributes.COLOR_0 is not None
    assert texture.gltf.meshes[0].primitives[0].attributes.COLOR_0 is None
    assert texture.gltf.materials[0].occlusionTexture.extras["aobake"]["occlusion"] == "multiplied"
    info = back.gltf.materials[0].occlusionTexture
    assert "aobake" not in (info.extras or {}) and info.index == 0  # the artist's own, as in the source
    for doc in (texture, back):
        assert not errors_of(validate(tmp_path / ("t.glb" if doc is texture else "v2.glb"))[0])


def test_a_layout_bake_then_high_to_low_does_not_multiply_the_lows_own_ao(tmp_path):
    """The artist's workflow: lay the low-poly out with a first bake (its own AO darkens the join), then
    bake the high-poly (here the same corner) onto it.  The high's AO is written as it is (as with
    --existing-occlusion replace), not times the low's own."""
    low = corner(tmp_path, orm(1.0))  # (an artist map of ones: the low's own AO is all that could compound)
    laid = tmp_path / "low_uv.glb"
    result = CliRunner().invoke(main, ["bake", str(low), str(laid), "--texture", str(SIZE), "--uv", "generate", "-q"])
    assert result.exit_code == 0, result.output
    outs = {}
    for name, flags in (("default", []), ("replace", ["--existing-occlusion", "replace"])):
        outs[name] = tmp_path / f"{name}.glb"
        result = CliRunner().invoke(main, ["bake", str(laid), str(outs[name]), "--high", str(low), "--texture",
                                           str(SIZE), "-q", *flags])
        assert result.exit_code == 0, result.output
    a, b = (_read_ao(open_document(p)) for p in outs.values())
    assert _read_ao(open_document(laid)).min() < 200 and b.min() < 200  # AO the two could compound
    assert np.abs(a - b).max() <= 1


def _vertex_ao(doc, encoding):
    prim = doc.gltf.meshes[0].primitives[0]
    if encoding == "attribute":
        return doc.accessor(prim.attributes._OCCLUSION)
    if encoding == "color":
        return doc.accessor(prim.attributes.COLOR_0)[:, 0]
    k = doc.gltf.materials[prim.material].occlusionTexture.texCoord
    u = doc.accessor(getattr(prim.attributes, f"TEXCOORD_{k}"))[:, 0]
    return (u * 256 - 0.5) / 255  # the ramp's 256 texels


@pytest.mark.parametrize("kind", [
    ("m.glb", ["--texture", str(SIZE), "--bit-depth", "16"]),
    ("m.gltf", ["--texture", str(SIZE), "--bit-depth", "16"]),
    ("m.glb", ["--texture", str(SIZE), "--pack-orm", "--bit-depth", "16"]),
    ("m.glb", ["--texture", str(SIZE), "--format", "exr"]),
    ("m.glb", ["--texture", str(SIZE), "--uv", "generate", "--bit-depth", "16"]),
    ("v.glb", ["--encoding", "color"]), ("v.glb", ["--encoding", "uv"]), ("v.glb", ["--encoding", "attribute"]),
])
def test_a_rebake_of_every_output_kind_gives_the_first_bakes_ao_again(tmp_path, kind):
    name, flags = kind
    src = corner(tmp_path, orm(0.5))
    first, second = tmp_path / "one" / name, tmp_path / "two" / name
    for a, b in ((src, first), (first, second)):
        b.parent.mkdir()
        result = CliRunner().invoke(main, ["bake", str(a), str(b), "-q", *flags])
        assert result.exit_code == 0, result.output
    docs = [open_document(p) for p in (first, second)]
    if "--texture" in flags:
        values = [_read_ao(d).astype(np.float64) / (65535 if "--format" not in flags else 65535) for d in docs]
        assert values[0].min() < 0.45  # the artist's 0.5 times some AO
        assert np.abs(values[0] - values[1]).max() <= 1.5 / 65535
    else:
        encoding = flags[1]
        values = [_vertex_ao(d, encoding) for d in docs]
        assert values[0].min() < 0.9
        np.testing.assert_allclose(values[1], values[0], atol=1 / 65535)
