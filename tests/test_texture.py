"""Texture bakes: texel-space oracle, padding, seams, texture vs vertex, UV paths, attribute rebuild, images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from aobake.estimators.calcao import calc_ao
from aobake.core.errors import OutputError, SettingsError
from aobake.io.gltf import open_document
from aobake.io.load import load_scene
from aobake.pipeline import bake, resolve_radius
from aobake.sampling.vertices import Samples, vertex_samples
from aobake.fields.exact import ExactSdf
from aobake.core.settings import DEFAULTS
from aobake.sampling.texels import TexelSamples, ao_images, texel_samples
from aobake.sampling.atlas import FILL_SLACK
from aobake.sampling.uv import MapGroup, UvPlan, plan_uvs
from aobake.output.texture import write_texture_output

from conftest import ROOT, asset, box_mesh, errors_of, read_image, validate, write_gltf

H = np.array([0.01, 0.04, 0.07, 0.10, 0.13])
A = 0.95 ** np.arange(5)
SAMPLE = ROOT / "samples" / "blocks.glb"


def floor_and_wall_scene(path, floor_width=0.25):
    """A floor top (material 0, UVs exactly its x/z extent) beside a wall at x = 0 (material 1, no UVs).

    Floor top: x in [-w, 0], z in [-0.5, 0.5], y = 0; u = (x + w) / w, v = z + 0.5.
    """
    w = floor_width
    top_v = np.array([[-w, 0, -0.5], [0, 0, -0.5], [0, 0, 0.5], [-w, 0, 0.5]], float)
    top_f = np.array([[0, 2, 1], [0, 3, 2]])  # wound to face +y
    uv = np.column_stack([(top_v[:, 0] + w) / w, top_v[:, 2] + 0.5])
    floor = box_mesh((-w, -0.1, -0.5), (0, 0, 0.5))
    keep = ~((floor.face_normals[:, 1] > 0.9))
    rest = trimesh.util.concatenate([trimesh.Trimesh(floor.vertices, floor.faces[keep], process=False),
                                     box_mesh((0, -0.1, -2), (1, 1, 2))])
    materials = [pygltflib.Material(name="floor"), pygltflib.Material(name="rest")]
    return write_gltf(path, [
        dict(vertices=top_v, faces=top_f, normals=np.tile([0, 1, 0], (4, 1)), uv=uv, material=0),
        dict(vertices=rest.vertices, faces=rest.faces, material=1)], materials)


def expected_floor_ao(width, floor_width=0.25):
    u = (np.arange(width) + 0.5) / width
    gap = floor_width * (1 - u)  # horizontal distance to the wall
    occ = (np.maximum(H[None, :] - gap[:, None], 0) * A).sum(axis=1)
    return np.clip(1 - 3 * occ, 0, 1)


def test_texel_oracle_floor_beside_wall(tmp_path):
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    out = tmp_path / "fw_ao.gltf"
    report = bake(src, out, DEFAULTS.replace(texture=64, radius=0.13, method="exact", bit_depth=16))
    floor = [g for g in report.uv if g["materials"][0]["material"] == 0][0]
    assert floor["uv"] == "TEXCOORD_0"
    pixels = read_image(tmp_path / "fw_ao_ao_floor.png")[:, :, 0]
    expected = np.broadcast_to(expected_floor_ao(64), (64, 64))
    # exact SDF, texel centres inside the quad: only 16-bit quantisation remains
    assert np.abs(pixels - expected).max() <= 0.5 / 65535 + 1e-6


def test_texel_oracle_through_the_grid(tmp_path):
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    bake(src, tmp_path / "o.gltf", DEFAULTS.replace(texture=64, radius=0.13, bit_depth=16))
    pixels = read_image(tmp_path / "o_ao_floor.png")[:, :, 0]
    # the grid's stated bound (test_ao_oracles): 3 * sum(0.95^i) * cell / 2 / s, cell = R / 12
    bound = 3 * A.sum() * (0.13 / 12 / 2)
    assert np.abs(pixels - expected_floor_ao(64)[None, :]).max() <= bound


def test_padding_fills_every_texel_within_reach():
    size, padding = 64, 5
    yy, xx = np.mgrid[0:size, 0:size]
    disc = ((xx - 20) ** 2 + (yy - 30) ** 2 < 8 ** 2).ravel()
    texel = np.flatnonzero(disc)
    ao = np.linspace(0.2, 0.9, len(texel))
    n = len(texel)
    samples = Samples(np.zeros((n, 3)), np.tile([0.0, 1.0, 0.0], (n, 1)), np.ones(n, bool))
    texels = TexelSamples(samples, np.zeros(n, np.int64), texel, np.ones(n))
    plan = UvPlan((MapGroup("g", (None,), (0,), None, ("test",), size, size),), (None,))
    (image,) = ao_images(texels, ao, plan, padding)
    from scipy.ndimage import distance_transform_edt

    covered = disc.reshape(size, size)
    assert (image.covered == covered).all()
    distance = distance_transform_edt(~covered)
    values = np.full(size * size, np.nan)
    values[texel] = ao
    values = values.reshape(size, size)
    near = (distance > 0) & (distance <= padding)
    # each texel within reach copies a nearest covered texel (any of those tied at that distance)
    cy, cx = np.nonzero(covered)
    for y, x in zip(*np.nonzero(near)):
        d2 = (cy - y) ** 2 + (cx - x) ** 2
        tied = values[cy[d2 == d2.min()], cx[d2 == d2.min()]]
        assert np.isclose(tied, image.values[y, x], atol=1e-6).any(), (y, x)
    assert np.allclose(image.values[covered], values[covered], atol=1e-6)
    assert np.allclose(image.values[distance > padding], ao.mean(), atol=1e-6)  # mip levels average right


def test_each_image_reads_only_its_own_samples():
    # two 8x8 images, sub-sampled texels (weights 1/2): image 1's samples must not leak into image 0
    texel = np.array([0, 0, 9, 9, 0, 0, 63])
    image_of = np.array([0, 0, 0, 0, 1, 1, 1])
    ao = np.array([0.2, 0.4, 0.6, 0.8, 0.9, 0.7, 0.1])
    weight = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1.0])
    n = len(texel)
    samples = Samples(np.zeros((n, 3)), np.tile([0.0, 1.0, 0.0], (n, 1)), np.ones(n, bool))
    groups = tuple(MapGroup(f"g{i}", (None,), (0,), None, ("test",), 8, 8) for i in range(2))
    first, second = ao_images(TexelSamples(samples, image_of, texel, weight), ao, UvPlan(groups, (None,)), 1)
    assert first.covered.sum() == 2 and second.covered.sum() == 2
    assert np.isclose(first.values[0, 0], 0.3) and np.isclose(first.values[1, 1], 0.7)
    assert np.isclose(second.values[0, 0], 0.8) and np.isclose(second.values[7, 7], 0.1)
    assert np.isclose(first.values[2, 1], 0.7) and np.isclose(first.values[5, 5], 0.5)  # padded; the mean
    assert second.values.dtype == np.float32


def _bilinear(image, uv):
    """Sample (H, W) ``image`` at glTF UVs like a GPU: texel centres at (i + 0.5) / W, clamped."""
    h, w = image.shape
    x = np.clip(uv[:, 0] * w - 0.5, 0, w - 1)
    y = np.clip(uv[:, 1] * h - 0.5, 0, h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    top = image[y0, x0] * (1 - fx) + image[y0, x1] * fx
    bottom = image[y1, x0] * (1 - fx) + image[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def _primitive_arrays(doc, prim, texcoord):
    pos = doc.accessor(prim.attributes.POSITION)
    uv = doc.accessor(getattr(prim.attributes, f"TEXCOORD_{texcoord}"))
    faces = doc.accessor(prim.indices).reshape(-1, 3).astype(np.int64)
    return pos, uv, faces


def seam_pairs(pos, uv, faces):
    """For every 3D edge shared by two triangles whose UVs differ there: the UVs of both sides, (E, 2, 2, 2)."""
    key = {tuple(p): i for i, p in enumerate(np.round(pos, 6).tolist())}
    vid = np.array([key[tuple(p)] for p in np.round(pos, 6).tolist()])
    sides = {}
    for f in faces:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            pa, pb = vid[a], vid[b]
            k = (min(pa, pb), max(pa, pb))
            ends = (uv[a], uv[b]) if pa < pb else (uv[b], uv[a])
            sides.setdefault(k, []).append(np.array(ends))
    return np.array([np.stack(s) for s in sides.values() if len(s) == 2 and not np.allclose(s[0], s[1])])


def test_seams_match_when_rendered_from_both_sides(tmp_path):
    out = tmp_path / "capsule_ao.glb"
    bake(asset("capsule.obj"), out, DEFAULTS.replace(texture=512, uv="generate"))
    doc = open_document(out)
    prim = doc.gltf.meshes[0].primitives[0]
    k = doc.gltf.materials[prim.material].occlusionTexture.texCoord
    pos, uv, faces = _primitive_arrays(doc, prim, k)
    pairs = seam_pairs(pos, uv, faces)
    assert len(pairs) > 20  # xatlas cut the capsule into charts
    from aobake.io.image import image_bytes, decode

    blob, _ = image_bytes(doc, doc.gltf.materials[prim.material].occlusionTexture.index)
    image = decode(blob)[:, :, 0]
    t = np.array([0.25, 0.5, 0.75])[:, None]
    a = [_bilinear(image, e[0, 0] * (1 - t) + e[0, 1] * t) for e in pairs]
    b = [_bilinear(image, e[1, 0] * (1 - t) + e[1, 1] * t) for e in pairs]
    diff = np.abs(np.concatenate(a) - np.concatenate(b))
    assert diff.mean() < 2 / 255 and np.percentile(diff, 99) < 12 / 255, (diff.mean(), diff.max())


def test_texture_agrees_with_vertex_bake_on_a_fine_mesh(tmp_path):
    # spot: 5.9k triangles on a clean UV atlas; the texture at each vertex's UV against the vertex AO
    src = asset("spot/spot_triangulated.obj")
    settings = DEFAULTS.replace(texture=1024, bit_depth=16, method="exact")
    out = tmp_path / "spot_ao.gltf"
    bake(src, out, settings)
    image = read_image(tmp_path / "spot_ao_ao.png")[:, :, 0]
    scene = load_scene(src)
    s = vertex_samples(scene)
    vertex_ao = calc_ao(ExactSdf(scene.vertices, scene.faces), s.points, s.normals,
                        resolve_radius(settings, scene), active=s.active).ao
    uv = scene.part_texcoords(scene.parts[0], 0)
    uv = uv - np.floor(uv)  # the sampler repeats
    texture_ao = _bilinear(image, uv)
    diff = np.abs(texture_ao - vertex_ao)[s.active]
    # stated tolerance: mean under 1/255, 99% within 8/255
    assert diff.mean() < 1 / 255 and np.percentile(diff, 99) < 8 / 255, (diff.mean(), np.percentile(diff, 99))


UV_PATHS = {  # asset: {material: expected set (None = generated)}
    "Duck.glb": {0: None},                                   # mirrored halves overlap
    "CesiumMilkTruck.glb": {0: None, 1: None, 2: None, 3: None},  # overlaps, no UVs
    "kenney-city/building-small-c.glb": {0: None},           # palette: zero-area UVs
    "quadknot.obj": {None: None},                            # zero-area UVs
    "stanford-bunny.obj": {None: None},                      # no UVs
    "deccer-cubes/SM_Deccer_Cubes_Textured_Complex.gltf": {m: None for m in range(5)},  # 100% overlap
    "spot/spot_triangulated.obj": {None: 0},                 # clean atlas (one chart pokes past u = 0)
    "WaterBottle/PF_WaterBottle_MR.gltf": {0: 0},            # clean atlas
    "capsule.obj": {None: 0},
    "TestScene.gltf": {0: None, 1: 0, 2: 1, 3: None, 4: 1},  # tiling TEXCOORD_0, clean TEXCOORD_1 on some
}


@pytest.mark.parametrize("name", sorted(UV_PATHS))
def test_uv_auto_takes_the_right_path(name):
    scene = load_scene(asset(name))
    plan = plan_uvs(scene, DEFAULTS.replace(texture=1024), generate=False)
    got = {m: g.texcoord for g in plan.groups for m in g.materials}
    assert got == UV_PATHS[name], [g.describe() for g in plan.groups]


def test_forced_uv_sets(tmp_path):
    scene = load_scene(asset("Duck.glb"))
    plan = plan_uvs(scene, DEFAULTS.replace(texture=256, uv="existing"), generate=False)
    assert plan.groups[0].texcoord == 0 and "overlap" in plan.groups[0].reasons[0]
    with pytest.raises(SettingsError, match="TEXCOORD_1"):
        plan_uvs(scene, DEFAULTS.replace(texture=256, uv="1"), generate=False)
    plan = plan_uvs(load_scene(asset("capsule.obj")), DEFAULTS.replace(texture=256, uv="generate"))
    assert plan.groups[0].texcoord is None and plan.layouts[0] is not None


def _corner_values(doc, prim, name, k=None):
    index = getattr(prim.attributes, name) if k is None else prim.targets[k][name]
    faces = doc.accessor(prim.indices).reshape(-1, 3) if prim.indices is not None else None
    return doc.accessor(index, raw=True)[faces.ravel()] if faces is not None else doc.accessor(index, raw=True)


@pytest.mark.parametrize("name", ["CesiumMilkTruck.glb", "TestScene.gltf", "Duck.glb",
                                  "deccer-cubes/SM_Deccer_Cubes_Textured_Complex.gltf",
                                  "kenney-city/building-small-c.glb", "mode5.gltf"])
def test_generated_layout_keeps_every_attribute(tmp_path, name):
    """Corner by corner, every attribute of every rebuilt primitive equals the original's."""
    src = asset(name)
    out = tmp_path / "o.glb"
    bake(src, out, DEFAULTS.replace(texture=128, uv="generate"))
    before, after = open_document(src), open_document(out)
    from aobake.io.load import triangulate_mode

    checked = 0
    for m, (old_mesh, new_mesh) in enumerate(zip(before.gltf.meshes, after.gltf.meshes)):
        for old, new in zip(old_mesh.primitives, new_mesh.primitives):
            if (old.mode or 4) not in (4, 5, 6):
                continue
            n_old = len(before.accessor(old.attributes.POSITION))
            idx = before.accessor(old.indices).ravel() if old.indices is not None else np.arange(n_old)
            old_faces = triangulate_mode(idx.astype(np.int64), old.mode or 4)
            new_faces = after.accessor(new.indices).reshape(-1, 3).astype(np.int64)
            assert new.mode in (None, 4) and len(new_faces) == len(old_faces)
            for attr, index in vars(old.attributes).items():
                if not isinstance(index, int):
                    continue
                a = before.accessor(index, raw=True)[old_faces.ravel()]
                b = after.accessor(getattr(new.attributes, attr), raw=True)[new_faces.ravel()]
                assert a.dtype == b.dtype and np.array_equal(a, b), (m, attr)
                checked += 1
            k = sum(1 for a in vars(old.attributes) if a.startswith("TEXCOORD_") and
                    getattr(old.attributes, a) is not None)
            assert getattr(new.attributes, f"TEXCOORD_{k}") is not None
            material = after.gltf.materials[new.material]
            assert material.occlusionTexture.texCoord == k
    assert checked
    report = validate(out)[0]
    assert report["issues"]["numErrors"] == 0 or errors_of(report) <= errors_of(validate(src)[0])


def test_morph_targets_skins_and_colours_survive_a_new_layout(tmp_path):
    """A primitive with COLOR_0 (normalized u8), JOINTS_0/WEIGHTS_0 and a morph target, rebuilt by xatlas."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    src = write_gltf(tmp_path / "s.glb", [dict(vertices=sphere.vertices, faces=sphere.faces,
                                              normals=sphere.vertex_normals)])
    gltf = pygltflib.GLTF2().load(str(src))
    doc = open_document(src)
    n = len(sphere.vertices)
    rng = np.random.default_rng(1)
    prim = gltf.meshes[0].primitives[0]
    doc.gltf = gltf
    prim.attributes.COLOR_0 = doc.add_accessor(rng.integers(0, 255, (n, 3)).astype(np.uint8), normalized=True)
    prim.attributes.JOINTS_0 = doc.add_accessor(rng.integers(0, 4, (n, 4)).astype(np.uint8))
    w = rng.random((n, 4)).astype(np.float32)
    prim.attributes.WEIGHTS_0 = doc.add_accessor(w / w.sum(axis=1, keepdims=True))
    prim.targets = [{"POSITION": doc.add_accessor((sphere.vertex_normals * 0.1).astype(np.float32), minmax=True)}]
    gltf.meshes[0].weights = [0.5]
    from aobake.io.gltf_write import gltf_files

    files, _ = gltf_files(doc, src, tmp_path / "rich.glb")
    (tmp_path / "rich.glb").write_bytes(files[tmp_path / "rich.glb"])
    out = tmp_path / "rich_ao.glb"
    bake(tmp_path / "rich.glb", out, DEFAULTS.replace(texture=128, uv="generate"))
    before, after = open_document(tmp_path / "rich.glb"), open_document(out)
    old, new = before.gltf.meshes[0].primitives[0], after.gltf.meshes[0].primitives[0]
    for name in ("POSITION", "NORMAL", "COLOR_0", "JOINTS_0", "WEIGHTS_0"):
        assert np.array_equal(_corner_values(before, old, name), _corner_values(after, new, name)), name
    assert after.gltf.accessors[new.attributes.COLOR_0].normalized
    assert np.array_equal(_corner_values(before, old, "POSITION", 0), _corner_values(after, new, "POSITION", 0))
    assert validate(out)[0]["issues"]["numErrors"] == 0


def _stage_images(src, settings):
    scene = load_scene(src)
    plan = plan_uvs(scene, settings)
    s = vertex_samples(scene)
    texels = texel_samples(scene, plan, s.normals, settings.supersample)
    ao = calc_ao(ExactSdf(scene.vertices, scene.faces), texels.samples.points, texels.samples.normals,
                 resolve_radius(settings, scene), active=texels.samples.active).ao
    return scene, plan, ao_images(texels, ao, plan, settings.texture_padding)


@pytest.mark.parametrize("bits,fmt,tolerance", [(8, "png", 0.5 / 255), (16, "png", 0.5 / 65535), (8, "exr", 0.0)])
def test_images_read_back_as_baked(tmp_path, bits, fmt, tolerance):
    settings = DEFAULTS.replace(texture=128, bit_depth=bits, image_format=fmt)
    scene, plan, images = _stage_images(SAMPLE, settings)
    out = tmp_path / "blocks_ao.gltf"
    written = write_texture_output(scene, plan, images, out, settings)
    suffix = "exr" if fmt == "exr" else "png"
    pixels = read_image(tmp_path / f"blocks_ao_ao.{suffix}")[:, :, 0]
    assert np.abs(pixels - images[0].values).max() <= tolerance + 1e-7
    if fmt == "exr":  # the glTF names a 16-bit PNG copy
        png = read_image(tmp_path / "blocks_ao_ao.png")[:, :, 0]
        assert np.abs(png - images[0].values).max() <= 0.5 / 65535 + 1e-7
    assert validate(out)[0]["issues"]["numErrors"] == 0
    assert out in written.files


def test_glb_embeds_the_image_and_gltf_points_at_a_file(tmp_path):
    bake(SAMPLE, tmp_path / "a.glb", DEFAULTS.replace(texture=64))
    bake(SAMPLE, tmp_path / "b.gltf", DEFAULTS.replace(texture=64))
    a, b = open_document(tmp_path / "a.glb"), open_document(tmp_path / "b.gltf")
    assert a.gltf.images[-1].bufferView is not None and a.gltf.images[-1].mimeType == "image/png"
    assert b.gltf.images[-1].uri == "b_ao.png" and (tmp_path / "b_ao.png").exists()
    for doc in (a, b):
        for material in doc.gltf.materials:
            info = material.occlusionTexture
            assert info is not None and (info.strength in (None, 1.0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.glb", "b.aobake.bin", "b.bin", "b.gltf", "b_ao.png"]


def test_pack_orm_keeps_roughness_and_metallic(tmp_path):
    src = asset("WaterBottle/PF_WaterBottle_MR.gltf")
    out = tmp_path / "bottle.gltf"
    report = bake(src, out, DEFAULTS.replace(texture=256, pack_orm=True))
    assert any("own occlusion map multiplied" in w for w in report.warnings)  # it had one: the ORM's R
    assert not any("replaced" in w for w in report.warnings)
    doc = open_document(out)
    material = doc.gltf.materials[0]
    mr = material.pbrMetallicRoughness.metallicRoughnessTexture.index
    assert material.occlusionTexture.index == mr
    packed = read_image(tmp_path / doc.gltf.images[doc.gltf.textures[mr].source].uri)
    original = read_image(src.parent / "PF_WaterBottle_MR_occlusionRoughnessMetallic.png")
    assert packed.shape[:2] == original.shape[:2]  # baked at the ORM image's size
    assert np.abs(packed[:, :, 1:3] - original[:, :, 1:3]).max() <= 0.5 / 255 + 1e-7
    assert not np.allclose(packed[:, :, 0], original[:, :, 0])
    assert validate(out)[0]["issues"]["numErrors"] == 0


def test_unlit_materials_get_no_map_unless_asked(tmp_path):
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    gltf = pygltflib.GLTF2().load(str(src))
    gltf.materials[1].extensions = {"KHR_materials_unlit": {}}
    gltf.extensionsUsed = ["KHR_materials_unlit"]
    gltf.save(str(tmp_path / "unlit.glb"))
    report = bake(tmp_path / "unlit.glb", tmp_path / "o.glb", DEFAULTS.replace(texture=32))
    assert [m["material"] for g in report.uv for m in g["materials"]] == [0]
    assert any("unlit" in w for w in report.warnings)
    report = bake(tmp_path / "unlit.glb", tmp_path / "o2.glb", DEFAULTS.replace(texture=32, include_unlit=True))
    assert sorted(m["material"] for g in report.uv for m in g["materials"]) == [0, 1]


def test_blended_primitives_receive_but_do_not_cast(tmp_path):
    top_v = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], float)
    floor = box_mesh((-1, -0.1, -1), (1, 0, 1))
    base = trimesh.Trimesh(floor.vertices, floor.faces[floor.face_normals[:, 1] < 0.9], process=False)
    glass = box_mesh((-2, 0.02, -2), (2, 0.03, 2))  # a pane just above the floor, wider than it
    materials = [pygltflib.Material(name="floor"), pygltflib.Material(name="glass", alphaMode="BLEND")]
    src = write_gltf(tmp_path / "g.glb", [
        dict(vertices=top_v, faces=[[0, 2, 1], [0, 3, 2]], normals=np.tile([0, 1, 0], (4, 1)), material=0),
        dict(vertices=base.vertices, faces=base.faces, material=0),
        dict(vertices=glass.vertices, faces=glass.faces, material=1)], materials)
    settings = DEFAULTS.replace(radius=0.13, encoding="attribute", method="exact")
    bake(src, tmp_path / "a.glb", settings)
    bake(src, tmp_path / "b.glb", settings.replace(blend_occludes=True))
    ao = [open_document(tmp_path / f).accessor(
        open_document(tmp_path / f).gltf.meshes[0].primitives[0].attributes._OCCLUSION).ravel()
        for f in ("a.glb", "b.glb")]
    # calcao.md with the pane 0.02..0.03 above: taps at 0.04..0.13 are 0.03 closer to it than to the floor
    occ = 0.03 * A[1:].sum()
    assert np.allclose(ao[0], 1.0, atol=1e-6)
    assert np.allclose(ao[1], 1 - 3 * occ, atol=1e-5)


def test_texture_bake_refuses_ply_output_before_baking(tmp_path):
    with pytest.raises(OutputError, match="glb or .gltf"):
        bake(SAMPLE, tmp_path / "o.ply", DEFAULTS.replace(texture=64))
    assert list(tmp_path.iterdir()) == []


def test_vertex_bake_never_unwraps(monkeypatch, tmp_path):
    import xatlas

    def boom(*a, **k):
        raise AssertionError("xatlas called by a vertex bake")

    monkeypatch.setattr(xatlas, "Atlas", boom)
    bake(SAMPLE, tmp_path / "o.glb")


def test_texture_bake_samples_only_texels(tmp_path):
    report = bake(SAMPLE, tmp_path / "o.glb", DEFAULTS.replace(texture=64))
    # one calcAO sample per covered (sub-)texel, never the vertices as well
    assert report.counts["samples"] <= 64 * 64
    assert report.counts["sdf_values_computed"] < report.counts["grid_nodes_dense"]


def test_supersampling_averages_sub_samples(tmp_path):
    src = floor_and_wall_scene(tmp_path / "fw.glb")
    one = bake(src, tmp_path / "a.gltf", DEFAULTS.replace(texture=32, radius=0.13, method="exact", bit_depth=16))
    four = bake(src, tmp_path / "b.gltf", DEFAULTS.replace(texture=32, radius=0.13, method="exact", bit_depth=16,
                                                           supersample=2))
    assert four.counts["samples"] > 3.5 * one.counts["samples"]
    pixels = read_image(tmp_path / "b_ao_floor.png")[0, :, 0]
    # each texel is the mean of its 2 x 2 sub-samples' closed-form AO
    u = (np.arange(64) + 0.5) / 64
    occ = (np.maximum(H[None, :] - 0.25 * (1 - u)[:, None], 0) * A).sum(axis=1)
    expected = np.clip(1 - 3 * occ, 0, 1).reshape(32, 2).mean(axis=1)
    assert np.abs(pixels - expected).max() <= 0.5 / 65535 + 1e-6


def test_nan_uvs_are_refused_by_auto_and_survive_when_forced(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    uv = (sphere.vertices[:, :2] + 1) / 2
    uv[0] = np.nan
    src = write_gltf(tmp_path / "nan.glb", [dict(vertices=sphere.vertices, faces=sphere.faces, uv=uv)])
    report = bake(src, tmp_path / "a.glb", DEFAULTS.replace(texture=32))
    assert report.uv[0]["uv"] == "generated (xatlas)"
    assert "NaN" in report.uv[0]["materials"][0]["reason"]
    report = bake(src, tmp_path / "b.glb", DEFAULTS.replace(texture=32, uv="existing"))
    assert report.uv[0]["uv"] == "TEXCOORD_0" and "NaN" in report.uv[0]["materials"][0]["reason"]
    assert 0 <= report.ao["min"] <= report.ao["max"] <= 1


@pytest.mark.parametrize("name, size", [("CesiumMilkTruck.glb", 2048), ("CesiumMilkTruck.glb", 1024),
                                        ("Duck.glb", 2048)])
def test_generated_charts_are_as_far_apart_as_reported(name, size):
    """xatlas packs small meshes on a grid half as fine (2048^2 and up); the charts must still lie the
    padding apart in texels and fill the square asked for (xatlas alone packs the truck into 1324^2 at
    1024^2).  Oracle: the texels nearest to two different charts meet halfway between them."""
    from scipy.ndimage import distance_transform_edt
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from aobake.sampling.raster import rasterize
    from aobake.sampling.atlas import generate_layout

    scene = load_scene(asset(name))
    members = [i for i, p in enumerate(scene.parts) if p.face_count]
    padding = DEFAULTS.replace(texture=size).texture_padding
    made = generate_layout(scene, members, size, padding)
    label = np.zeros(size * size, np.int64)
    first = 1
    for layout in made.layouts.values():
        f, m = layout.faces, len(layout.uv)
        # a chart: faces joined by their UV vertices, or by vertices at the very same UV (xatlas splits
        # vertices that differ in normal or chunk)
        _, same = np.unique(layout.uv, axis=0, return_inverse=True)
        graph = coo_matrix((np.ones(2 * len(f) + m), (np.r_[f[:, 0], f[:, 0], np.arange(m)],
                                                      np.r_[f[:, 1], f[:, 2], m + same.ravel()])),
                           shape=(m + same.max() + 1,) * 2)
        _, chart = connected_components(graph, directed=False)
        hits = rasterize(layout.tri_uv * size, size, size, strict=True)
        label[hits.sample] = first + chart[f[layout.tri_face[hits.tri], 0]]
        first += chart.max() + 1
    label = label.reshape(size, size)
    dist, (iy, ix) = distance_transform_edt(label == 0, return_indices=True)
    owner = label[iy, ix]
    gaps = []
    for a, b, da, db in ((owner[:, 1:], owner[:, :-1], dist[:, 1:], dist[:, :-1]),
                         (owner[1:], owner[:-1], dist[1:], dist[:-1])):
        meet = a != b
        gaps.append((da[meet] + db[meet] + 1).min())
    # texel centres inside triangles: a chart's outline lies up to a texel beyond its centres
    assert min(gaps) >= made.gap - 2, (min(gaps), made.gap)
    assert made.fits and made.gap >= padding
    ys, xs = np.nonzero(label)
    assert max(xs.max(), ys.max()) >= (1 - FILL_SLACK) * size - padding - 2  # the charts reach across


def test_a_generated_layout_stays_inside_its_image(assets_dir):
    """xatlas's repack of UV meshes may place charts beyond the width and height it reports (the car kit's
    tractor: up to 1.047 of the side at 512^2, 1.47 at 128^2); the side is the charts' real extent, so
    every UV lies in the unit square and no chart falls off the image."""
    from aobake.sampling.atlas import generate_layout

    pytest.importorskip("pxr", reason="usd-core is not installed (pip install -e '.[test]')")
    scene = load_scene(asset("usd/USD_Mini_Car_Kit/assets/vehicles/tractor/asset/tractorFullAsset.usda"))
    for size in (128, 512):
        made = generate_layout(scene, list(range(len(scene.parts))), size, 2)
        uv = np.concatenate([layout.uv for layout in made.layouts.values()])
        assert uv.min() >= 0 and uv.max() <= 1, (size, uv.max())


def test_an_empty_atlas_is_not_repacked():
    """xatlas drops every face it finds degenerate; an atlas with nothing in it fills nothing (the fuzz run
    found a mutated STL whose faces all collapsed: a division by its zero width)."""
    import xatlas

    from aobake.sampling.atlas import fill

    atlas = xatlas.Atlas()
    atlas.add_mesh(np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32))
    atlas.generate()
    packed, side = fill(atlas, 64, 4)
    assert side == 0 and all(len(uv) == 0 or np.isfinite(uv).all() for _, _, uv in packed)


def test_an_atlas_whose_padding_cannot_fit_is_scaled_with_a_warning(tmp_path):
    """400 separate triangles 8 texels apart need more than 64^2 for their padding alone: the pack is scaled
    down to fit, and the report says the gap reached and the size that holds the padding."""
    rng = np.random.default_rng(3)
    corners = rng.uniform(0, 10, (400, 1, 3)) + np.array([[0, 0, 0], [0.3, 0, 0], [0, 0.3, 0.1]])
    mesh = trimesh.Trimesh(corners.reshape(-1, 3), np.arange(1200).reshape(-1, 3), process=False)
    src = tmp_path / "confetti.ply"
    mesh.export(src)
    scene = load_scene(src)
    plan = plan_uvs(scene, DEFAULTS.replace(texture=64, padding=8))
    note = [n for n in plan.notes if n.startswith("generated atlas")]
    assert len(note) == 1 and "can't be 8 texels apart in 64^2" in note[0], plan.notes
    gap = float(note[0].split("they are ")[1].split(" apart")[0])
    side = int(note[0].split("(a ")[1].split("^2")[0])
    assert 0 < gap < 8 and side in (128, 256, 512, 1024)
    uv = np.concatenate([layout.uv for layout in plan.layouts if layout is not None])
    assert uv.min() >= 0 and uv.max() <= 1
    assert plan_uvs(scene, DEFAULTS.replace(texture=side, padding=8)).notes == ()  # the size it names holds them


@pytest.mark.parametrize("seed", range(4))
def test_nearest_covered_texel_is_scipys_feature_transform(seed):
    """The padding's compiled feature transform against scipy's: the same distance everywhere, and the texel
    it picks is covered and at that distance (ties may pick another)."""
    from scipy.ndimage import distance_transform_edt

    from aobake.sampling.texels import nearest_covered

    rng = np.random.default_rng(seed)
    shape = [(64, 64), (97, 33), (1, 50), (300, 7)][seed]
    covered = rng.random(shape) < [0.02, 0.3, 0.1, 0.001][seed]
    covered[rng.integers(shape[0]), rng.integers(shape[1])] = True
    d2, iy, ix = nearest_covered(covered)
    want = distance_transform_edt(~covered)
    assert np.array_equal(np.sqrt(d2), want)
    assert covered[iy, ix].all()
    yy, xx = np.indices(shape)
    assert np.array_equal((yy - iy) ** 2 + (xx - ix) ** 2, d2)


@pytest.mark.parametrize("seed", [0, 1])
def test_coverage_counts_are_the_strict_samples_counted(seed):
    from aobake.sampling.raster import coverage_counts, rasterize

    # overlapping random triangles, some on texel-centre edges (x.5), a degenerate one, one off the image
    rng = np.random.default_rng(seed)
    tri = rng.uniform(-2, 34, size=(60, 3, 2))
    tri[:10] = np.floor(tri[:10]) + 0.5
    tri[10] = [[3, 3], [6, 6], [9, 9]]
    tri[11] += 100
    counts = coverage_counts(tri, 32, 24)
    hits = rasterize(tri, 32, 24, strict=True)
    assert counts.shape == (24, 32) and (counts > 1).any()
    assert np.array_equal(counts.ravel(), np.bincount(hits.sample, minlength=32 * 24))


@pytest.mark.parametrize("n", [1, 2])
def test_the_banded_scatter_kernels_equal_one_band_bit_for_bit(n):
    """The kernels that scatter into images run parallel over bands of rows (``jit.row_bands``): any cut
    into bands (here seven, two of them empty) gives what one serial band gives, the sums in the same
    order; and a texel's kept hits weigh 1 in all."""
    from aobake.sampling.raster import _count_pass, _sample_ranges
    from aobake.sampling.texels import _nearest_kernel, _texel_sums

    rng = np.random.default_rng(5)
    width, height = 40, 30
    row = width * n
    tri = rng.uniform(-2, 42, size=(80, 3, 2))
    k0, span = _sample_ranges(tri, width, height, 1, 0.0)
    sample = rng.integers(0, row * height * n, 5000)
    dist = np.round(rng.random(5000), 1)  # ties: several hits at their sample's least distance
    texel, ao = rng.integers(0, width * height, 5000), np.linspace(0.0, 1.0, 5000) ** 3
    size = int(sample.max()) + 1
    texel_rows = {1: np.array([0, height]), 7: np.array([0, 0, 2, 9, 9, 18, 29, height])}

    def run(cut):
        rows = texel_rows[cut]
        keep, weight = np.empty(len(sample), np.bool_), np.empty(len(sample))
        _nearest_kernel(sample, dist, size, row, n, width, np.minimum(rows * row * n, size), keep, weight)
        counts = np.zeros(width * height, np.int32)
        _count_pass(tri, k0, span, width, rows * width, counts)
        total, weights = np.zeros((height, width)), np.zeros((height, width))
        _texel_sums(np.zeros(5000, np.int64), texel, weight + 0.1, ao, 0, rows * width, total, weights)
        return keep, weight, counts, total, weights

    one, seven = run(1), run(7)
    for a, b in zip(one, seven):
        assert np.array_equal(a, b)
    keep, weight = one[:2]
    kept_texels = np.unique(sample[keep] // row // n * width + sample[keep] % row // n)
    assert keep.sum() < len(sample) and np.isclose(weight.sum(), len(kept_texels))


def _two_material_scene(tmp_path):
    """A floor and a wall standing on it, each with its own material and non-overlapping UVs."""
    floor = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(
        np.array([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2.0]]), np.array([[0, 2, 1], [0, 3, 2]]), 0.25))
    wall = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(
        np.array([[1, 0, 0], [1, 0, 2], [1, 1, 2], [1, 1, 0.0]]), np.array([[0, 2, 1], [0, 3, 2]]), 0.25))
    mats = [pygltflib.Material(name="Floor", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(metallicFactor=0)),
            pygltflib.Material(name="Wall", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(metallicFactor=0))]
    return write_gltf(tmp_path / "room.glb", [
        dict(vertices=floor.vertices, faces=floor.faces, uv=floor.vertices[:, [0, 2]] / 2, material=0),
        dict(vertices=wall.vertices, faces=wall.faces, uv=wall.vertices[:, [2, 1]] / [2, 1], material=1)],
        materials=mats)


def test_maps_only_are_the_maps_a_gltf_bake_embeds_byte_for_byte(tmp_path):
    """``OUT.png`` writes just the AO maps on the model's own UVs: one per material, named after it, each
    the very PNG a .glb bake of the same model embeds; EXR too; nothing else is written."""
    source = _two_material_scene(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    bake(source, out / "room.glb", texture=128)
    report = bake(source, out / "room_ao.png", texture=128)
    doc = open_document(out / "room.glb")
    views = doc.gltf.bufferViews
    embedded = {img.name: bytes(doc.buffers[views[img.bufferView].buffer][
        views[img.bufferView].byteOffset or 0:][:views[img.bufferView].byteLength]) for img in doc.gltf.images}
    assert sorted(p.name for p in out.iterdir()) == ["room.glb", "room_ao_Floor.png", "room_ao_Wall.png"]
    for material in ("Floor", "Wall"):
        assert (out / f"room_ao_{material}.png").read_bytes() == embedded[f"room_ao_{material}"]
    assert len(report.outputs) == 2
    exr = bake(source, out / "room_ao.exr", texture=128)
    assert sorted(Path(p).name for p in exr.outputs) == ["room_ao_Floor.exr", "room_ao_Wall.exr"]
    values = read_image(out / "room_ao_Wall.exr")
    png = read_image(out / "room_ao_Wall.png")
    assert np.abs(values - png).max() <= 0.5 / 255 + 1e-6


def test_maps_only_without_uvs_need_a_generated_layout_and_write_it(tmp_path):
    from aobake.core.errors import AobakeError

    box = tmp_path / "box.obj"
    trimesh.util.concatenate([box_mesh((0, 0, 0), (1, 1, 1)), box_mesh((-1, -0.2, -1), (2, 0, 2))]).export(box)
    with pytest.raises(AobakeError, match="--uv generate"):
        bake(box, tmp_path / "box_ao.png", texture=64)
    assert not list(tmp_path.glob("box_ao*"))
    with pytest.raises(AobakeError, match="--pack-orm"):
        bake(box, tmp_path / "box_ao.png", texture=64, uv="generate", pack_orm=True)
    with pytest.raises(AobakeError, match="add --texture"):
        bake(box, tmp_path / "box_ao.png")
    with pytest.raises(AobakeError, match="--format exr and a .png output disagree"):
        bake(box, tmp_path / "box_ao.png", texture=64, uv="generate", image_format="exr")
    report = bake(box, tmp_path / "box_ao.png", texture=64, uv="generate")
    assert sorted(p.name for p in tmp_path.glob("box_ao*")) == ["box_ao.png", "box_ao_layout.glb"]
    assert any("fits a new layout only" in c for c in report.changes)
    assert errors_of(validate(tmp_path / "box_ao_layout.glb")[0]) == set()


def _one_material_scene(tmp_path):
    """The floor and the wall of ``_two_material_scene`` in one material, side by side in one UV set."""
    floor = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(
        np.array([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2.0]]), np.array([[0, 2, 1], [0, 3, 2]]), 0.25))
    wall = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(
        np.array([[1, 0, 0], [1, 0, 2], [1, 1, 2], [1, 1, 0.0]]), np.array([[0, 2, 1], [0, 3, 2]]), 0.25))
    mat = pygltflib.Material(name="Room", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(metallicFactor=0))
    return write_gltf(tmp_path / "room1.glb", [
        dict(vertices=floor.vertices, faces=floor.faces, uv=floor.vertices[:, [0, 2]] / [4, 2], material=0),
        dict(vertices=wall.vertices, faces=wall.faces, uv=0.5 + wall.vertices[:, [2, 1]] / [4, 2], material=0)],
        materials=[mat])


def test_pack_into_writes_one_channel_and_keeps_the_others_bit_for_bit(tmp_path):
    """--pack-into MASK --channel g: the copy's G is the AO map (as the image's type quantises it), every
    other channel the source's own values; 16-bit RGB into R with a glTF output, beside it; the source is
    never touched."""
    from aobake.io.image import encode_native, read_native

    source = _one_material_scene(tmp_path)
    rng = np.random.default_rng(5)
    mask8, mask16 = tmp_path / "mask.png", tmp_path / "orm16.png"
    mask8.write_bytes(encode_native(rng.integers(0, 256, (128, 128, 4)).astype(np.uint8), ".png"))
    mask16.write_bytes(encode_native(rng.integers(0, 65536, (128, 128, 3)).astype(np.uint16), ".png"))
    before = mask8.read_bytes(), mask16.read_bytes()
    bake(source, tmp_path / "ao8.png", texture=128)
    bake(source, tmp_path / "ao16.png", texture=128, bit_depth=16)
    bake(source, tmp_path / "room_mask.png", texture=128, pack_into=mask8, channel="g")
    bake(source, tmp_path / "room.glb", texture=128, pack_into=mask16, channel="r")
    got8, src8, ao8 = (read_native(tmp_path / n) for n in ("room_mask.png", "mask.png", "ao8.png"))
    assert got8.dtype == np.uint8 and np.array_equal(got8[..., [0, 2, 3]], src8[..., [0, 2, 3]])
    assert np.array_equal(got8[..., 1], ao8[..., 0]) and (ao8 < 255).any()
    got16, src16, ao16 = (read_native(tmp_path / n) for n in ("room_orm16.png", "orm16.png", "ao16.png"))
    assert got16.dtype == np.uint16 and np.array_equal(got16[..., 1:], src16[..., 1:])
    assert np.array_equal(got16[..., 0], ao16[..., 0])
    assert (mask8.read_bytes(), mask16.read_bytes()) == before


def test_pack_into_refuses_what_it_cannot_fill_before_baking(tmp_path):
    from aobake.core.errors import AobakeError
    from aobake.io.image import encode_native

    one, two = _one_material_scene(tmp_path), _two_material_scene(tmp_path)
    rgb = tmp_path / "rgb.png"
    rgb.write_bytes(encode_native(np.zeros((128, 128, 3), np.uint8), ".png"))
    cases = [(dict(source=one, texture=64, pack_into=rgb), "is 128x128, and the AO map 64x64"),
             (dict(source=one, texture=128, pack_into=rgb, channel="a"), "has 3 channel"),
             (dict(source=two, texture=128, pack_into=rgb), "takes one image"),
             (dict(source=one, texture=128, pack_into=rgb, uv="generate"), "generated a new layout"),
             (dict(source=one, texture=128, pack_into=tmp_path / "none.png"), "no such image"),
             (dict(source=one, texture=128, pack_into=rgb, pack_orm=True), "pick one"),
             (dict(source=one, pack_into=rgb), "add --texture")]
    for kw, message in cases:
        src = kw.pop("source")
        with pytest.raises(AobakeError, match=message):
            bake(src, tmp_path / "out.png", **kw)
        assert not (tmp_path / "out.png").exists()
    with pytest.raises(AobakeError, match="never overwrites"):
        bake(one, rgb, texture=128, pack_into=rgb)
