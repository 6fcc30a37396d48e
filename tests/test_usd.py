"""USD in and out (aobake/io/usd.py, aobake/output/usd.py), against usd-core itself: the shared car kit as
studios lay one out, USD files the tests write from the shared glTF assets (the same AO whichever way an
asset arrives), the output re-read where a renderer looks for the AO, usd-core's own validators, and bad
stages."""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("pxr", reason="usd-core is not installed (pip install -e '.[test]')")

from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdValidation  # noqa: E402

from aobake import bake, compute_ao  # noqa: E402
from aobake.core.errors import LoadError, OutputError  # noqa: E402
from aobake.core.settings import DEFAULTS  # noqa: E402
from aobake.io.image import decode  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.tools.cli import main  # noqa: E402
from conftest import ASSETS, asset, errors_of, read_image, validate  # noqa: E402
from usd_scenes import box, gltf_to_usd, new_stage  # noqa: E402

KIT = ASSETS / "usd" / "USD_Mini_Car_Kit"
TRACTOR = KIT / "assets" / "vehicles" / "tractor" / "asset" / "tractorFullAsset.usda"
SMALL = DEFAULTS.replace(radius_fraction=0.1)


def tractor() -> Path:
    return asset("usd/USD_Mini_Car_Kit/assets/vehicles/tractor/asset/tractorFullAsset.usda")


def kit_hashes() -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(KIT.rglob("*")) if p.is_file()}


def problems(path: Path) -> set[tuple[str, str]]:
    """usd-core's validation of the stage at ``path``, every registered validator: (name, message) of each
    error (warnings aside), with the temporary and output folders' names out of the messages."""
    stage = Usd.Stage.Open(str(path))
    context = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    found = set()
    for error in context.Validate(stage):
        if error.GetType() == UsdValidation.ValidationErrorType.Error:
            found.add((str(error.GetName()), str(error.GetMessage()).replace(str(path.parent), "")))
    return found


def primvar_per_corner(prim, name: str) -> np.ndarray:
    """A primvar's value at every face corner of its mesh, as a renderer expands it."""
    mesh = UsdGeom.Mesh(prim)
    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    values = np.asarray(primvar.ComputeFlattened(Usd.TimeCode.Default()), np.float64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
    interpolation = primvar.GetInterpolation()
    assert interpolation in ("vertex", "faceVarying"), interpolation
    return values[indices] if interpolation == "vertex" else values


def corner_ao(scene, ao) -> dict[str, np.ndarray]:
    """{mesh path: the bake's AO at each face corner} (corners no triangle holds: NaN)."""
    out = {}
    for m, mesh in enumerate(scene.usd.meshes):
        values = np.full(mesh.corners, np.nan)
        for part in scene.parts:
            if part.mesh == m:
                record = mesh.primitives[part.primitive]
                values[record.corners] = ao[part.vertex_offset + record.corner_vertex]
        out[mesh.path] = values
    return out


# -- reading ---------------------------------------------------------------------------------------------------

def test_the_kit_composes_references_variants_and_materials_from_other_layers():
    scene = load_scene(tractor())
    source = scene.usd
    assert scene.format == "usd" and source.up_axis == "Y" and source.meters_per_unit == 1.0
    paths = [m.path for m in source.meshes]
    assert paths == ["/tractor/tractor/geo/tractor", "/tractor/tractor/geo/tractorShovel",
                     "/tractor/wheel1/wheelWideAsset/geo/wheelWide", "/tractor/wheel2/wheelBlackAsset/geo/wheelBlack",
                     "/tractor/wheel3/wheelWideAsset/geo/wheelWide", "/tractor/wheel4/wheelBlackAsset/geo/wheelBlack"]
    selected = {(p, v) for p, s, v in source.variants if s == "wheels"}
    assert selected == {("/tractor/wheel1", "wheelWide"), ("/tractor/wheel2", "wheelBlack"),
                        ("/tractor/wheel3", "wheelWide"), ("/tractor/wheel4", "wheelBlack")}
    # the body's six GeomSubsets, each bound (from another layer) to its own material
    body = source.meshes[0]
    assert len(body.primitives) == 6 and all(r.subset and r.material for r in body.primitives)
    assert {r.material.rsplit("/", 1)[-1] for r in body.primitives} >= {"redMaterial", "windowMaterial"}
    assert all(m.uv_names == ("map1",) for m in source.meshes)
    # the wheels stand where their matrix4d ops put them: mirrored pairs about x = 0
    centres = [scene.vertices[p.vertex_offset: p.vertex_offset + p.vertex_count].mean(axis=0)
               for p in scene.parts if p.mesh in (2, 4) and p.primitive == 0]
    assert centres[0][0] > 30 and centres[1][0] < -30
    assert len(scene.faces) == sum(p.face_count for p in scene.parts) == 1988


def test_every_vehicle_of_the_kit_loads(assets_dir):
    for full in sorted((KIT / "assets" / "vehicles").glob("*/asset/*FullAsset.usda")):
        scene = load_scene(full)
        assert len(scene.usd.meshes) >= 5 and len(scene.faces) > 500, full


def test_a_variant_selection_changes_what_is_baked_and_touches_no_file(tmp_path, assets_dir):
    before = kit_hashes()
    scene = load_scene(tractor(), {"wheels": "wheelRed"})
    assert [m.path for m in scene.usd.meshes][2:] == [f"/tractor/wheel{i}/wheelRedAsset/geo/wheelRed"
                                                      for i in range(1, 5)]
    out = tmp_path / "red.usda"  # the layer pins the selection it was baked with
    result = CliRunner().invoke(main, ["bake", str(tractor()), str(out), "--usd-variant", "wheels=wheelRed", "-q"])
    assert result.exit_code == 0, result.output
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/tractor/wheel2/wheelRedAsset/geo/wheelRed")).HasPrimvar("ao")
    with pytest.raises(LoadError, match="no variant 'wheelGold'"):
        load_scene(tractor(), {"wheels": "wheelGold"})
    with pytest.raises(LoadError, match="no prim has a variant set named 'colour'"):
        load_scene(tractor(), {"colour": "red"})
    assert kit_hashes() == before


def test_meshes_polygons_holes_orientation_subdivision_purpose_and_visibility(tmp_path):
    stage = new_stage(tmp_path / "cases.usda")
    box(stage, "/world/quads", (0, 0, 0), (1, 1, 1))
    box(stage, "/world/left", (2, 0, 0), (3, 1, 1), left_handed=True)
    holed = box(stage, "/world/holed", (4, 0, 0), (5, 1, 1))
    holed.CreateHoleIndicesAttr([0])
    box(stage, "/world/cage", (6, 0, 0), (7, 1, 1), scheme=None)  # USD's default scheme: catmullClark
    UsdGeom.Imageable(box(stage, "/world/proxy", (0, 3, 0), (1, 4, 1))).CreatePurposeAttr(UsdGeom.Tokens.proxy)
    UsdGeom.Imageable(box(stage, "/world/guide", (0, 5, 0), (1, 6, 1))).CreatePurposeAttr(UsdGeom.Tokens.guide)
    box(stage, "/world/hidden", (0, 7, 0), (1, 8, 1)).MakeInvisible()
    stage.GetRootLayer().Save()
    scene = load_scene(tmp_path / "cases.usda")
    meshes = {m.path.rsplit("/", 1)[-1]: m for m in scene.usd.meshes}
    assert set(meshes) == {"quads", "left", "holed", "cage"}  # proxy, guide and invisible prims skipped
    faces = {p.name.split(" ")[0].rsplit("/", 1)[-1]: p for p in scene.parts}
    assert faces["quads"].face_count == 12 and faces["holed"].face_count == 10
    # both windings give outward triangles: the face normals point away from each box's centre
    for name in ("quads", "left"):
        part = faces[name]
        tri = scene.faces[part.face_offset: part.face_offset + part.face_count]
        centre = scene.vertices[tri].mean(axis=(0, 1))
        outward = np.einsum("ij,ij->i", scene.face_cross()[part.face_offset: part.face_offset + part.face_count],
                            scene.vertices[tri].mean(axis=1) - centre)
        assert (outward > 0).all(), name
    # faceVarying st splits the corners: 4 vertices a quad, 24 a box; st arrives with v flipped
    assert faces["quads"].vertex_count == 24 and meshes["quads"].uv_names == ("st",)
    assert not meshes["quads"].per_point
    uv = scene.part_texcoords(faces["quads"], 0)
    assert uv.min() >= 0 and uv.max() <= 1 and np.isclose(uv[:, 1].max(), 1 - 0.05 / 3)
    assert meshes["cage"].subdivision == "catmullClark"
    assert any("catmullClark subdivision" in w and "control cage" in w for w in scene.warnings)


def test_instanceable_prims_and_point_instancers_are_expanded(tmp_path):
    proto = new_stage(tmp_path / "proto.usda")
    box(proto, "/world/geo", (0, 0, 0), (1, 1, 1))
    proto.GetRootLayer().Save()
    stage = new_stage(tmp_path / "scene.usda")
    for i, x in enumerate((0.0, 1.5)):
        inst = UsdGeom.Xform.Define(stage, f"/world/inst{i}")
        inst.AddTranslateOp().Set(Gf.Vec3d(x, 0, 0))
        inst.GetPrim().GetReferences().AddReference("./proto.usda")
        inst.GetPrim().SetInstanceable(True)
    loaded = UsdGeom.Xform.Define(stage, "/world/loaded")  # a payload, loaded as every payload is
    loaded.AddTranslateOp().Set(Gf.Vec3d(0, 0, 3))
    loaded.GetPrim().GetPayloads().AddPayload("./proto.usda")
    points = UsdGeom.PointInstancer.Define(stage, "/world/scatter")
    box(stage, "/world/scatter/Prototypes/pebble", (0, 0, 0), (0.2, 0.2, 0.2))
    points.CreatePrototypesRel().SetTargets(["/world/scatter/Prototypes/pebble"])
    points.CreateProtoIndicesAttr([0, 0, 0])
    points.CreatePositionsAttr([Gf.Vec3f(0, 2, 0), Gf.Vec3f(1, 2, 0), Gf.Vec3f(2, 2, 0)])
    stage.GetRootLayer().Save()
    scene = load_scene(tmp_path / "scene.usda")
    meshes = scene.usd.meshes
    assert [m.path for m in meshes[:3]] == ["/world/inst0/geo", "/world/inst1/geo", "/world/loaded/geo"]
    assert [m.instance_root for m in meshes[:3]] == ["/world/inst0", "/world/inst1", None]
    assert [m.instancer for m in meshes[3:]] == ["/world/scatter"] * 3  # the prototype itself is not drawn
    lows = sorted(tuple(np.round(scene.vertices[p.vertex_offset: p.vertex_offset + p.vertex_count].min(axis=0), 6))
                  for p in scene.parts)
    assert lows == [(0, 0, 0), (0, 0, 3), (0, 2, 0), (1, 2, 0), (1.5, 0, 0), (2, 2, 0)]
    out = tmp_path / "scene_ao.usda"
    report = bake(tmp_path / "scene.usda", out, SMALL)
    assert any("point-instanced" in w for w in report.warnings)
    result = Usd.Stage.Open(str(out))
    assert not result.GetPrimAtPath("/world/inst0").IsInstance()  # made local in the layer, not in the file
    assert Usd.Stage.Open(str(tmp_path / "scene.usda")).GetPrimAtPath("/world/inst0").IsInstance()
    faces0, faces1 = (primvar_per_corner(result.GetPrimAtPath(f"/world/inst{i}/geo"), "ao") for i in (0, 1))
    assert not np.allclose(faces0, faces1)  # each instance's own surroundings
    assert problems(out) <= problems(tmp_path / "scene.usda")


def test_the_same_ao_whether_the_truck_arrives_as_gltf_or_as_usd(tmp_path, assets_dir):
    """Per corner, within one 8-bit step, the field's answer and the hidden samples' rays alike: their rays
    are drawn from each sample's place in the asset's frame (``raytrace.point_keys``), which USD's welding
    of corners into other vertices does not change."""
    glb = asset("CesiumMilkTruck.glb")
    reference = load_scene(glb)
    expected = {s: compute_ao(reference, s).vertex_ao[reference.faces] for s in (DEFAULTS.replace(hidden_rays=0),
                                                                                  DEFAULTS)}
    for up, meters in (("Y", 1.0), ("Z", 0.01)):  # a Z-up stage in centimetres arrives the same
        usd = gltf_to_usd(glb, tmp_path / f"truck_{up}.usda", up=up, meters=meters)
        scene = load_scene(usd)
        assert len(scene.faces) == len(reference.faces)
        assert np.abs(scene.vertices[scene.faces] - reference.vertices[reference.faces]).max() < 1e-9
        for settings, ao in expected.items():
            got = compute_ao(scene, settings).vertex_ao[scene.faces]
            assert np.abs(got - ao).max() < 1 / 255, (up, settings.hidden_rays)


def test_a_texture_bake_on_its_own_uvs_matches_the_gltfs(tmp_path, assets_dir):
    gltf = asset("WaterBottle/PF_WaterBottle_MR.gltf")  # its UVs carry a bake (the truck's overlap)
    usd = gltf_to_usd(gltf, tmp_path / "bottle.usdc", quads=True)  # triangle pairs as quads
    assert 4 in set(UsdGeom.Mesh(Usd.Stage.Open(str(usd)).GetPrimAtPath("/asset/n0/mesh"))
                    .GetFaceVertexCountsAttr().Get())
    settings = DEFAULTS.replace(texture=128)
    a, b = compute_ao(gltf, settings), compute_ao(usd, settings)
    assert [g.texcoord for g in a.plan.groups] == [g.texcoord for g in b.plan.groups] == [0]
    image, twin = a.images[0], b.images[0]
    assert (image.covered == twin.covered).mean() > 0.999
    both = image.covered & twin.covered
    assert np.abs(image.values[both] - twin.values[both]).max() < 1 / 255


# -- writing ---------------------------------------------------------------------------------------------------

def test_a_vertex_bake_is_a_layer_over_the_unchanged_input_with_primvars_ao(tmp_path, assets_dir):
    before = kit_hashes()
    out = tmp_path / "tractor_ao.usda"
    report = bake(tractor(), out, SMALL)
    assert kit_hashes() == before and list(report.outputs) == [str(out)]
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert len(layer.subLayerPaths) == 1 and not Path(layer.subLayerPaths[0]).is_absolute()
    assert (out.parent / layer.subLayerPaths[0]).resolve() == tractor().resolve()
    assert layer.pseudoRoot.GetInfo("upAxis") == "Y" and layer.pseudoRoot.GetInfo("defaultPrim") == "tractor"
    scene = load_scene(tractor())
    expected = corner_ao(scene, compute_ao(scene, SMALL).vertex_ao)
    stage = Usd.Stage.Open(str(out))
    for path, ao in expected.items():  # round trip: the AO a renderer reads, corner by corner
        got = primvar_per_corner(stage.GetPrimAtPath(path), "ao")
        held = np.isfinite(ao)
        assert held.all() and np.abs(got[held] - ao[held]).max() < 1e-6, path
    assert problems(out) <= problems(tractor())


def test_vertex_maps_and_display_color_on_request(tmp_path, assets_dir):
    out = tmp_path / "tractor_maps.usdc"
    result = CliRunner().invoke(main, ["bake", str(tractor()), str(out), "--maps", "ao,bent-normal,thickness",
                                       "--usd-display-color", "-q"])
    assert result.exit_code == 0, result.output
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/tractor/tractor/geo/tractorShovel")
    ao = primvar_per_corner(prim, "ao")
    bent = primvar_per_corner(prim, "bentNormal")
    assert np.allclose(np.linalg.norm(bent, axis=1), 1, atol=1e-5)
    thickness = primvar_per_corner(prim, "thickness")
    assert 0 <= thickness.min() and thickness.max() <= 1
    shown = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
    assert shown.GetInterpolation() == "faceVarying"
    colour = np.asarray(shown.ComputeFlattened(), np.float64)
    given = Usd.Stage.Open(str(tractor()))
    base = np.asarray(UsdGeom.PrimvarsAPI(given.GetPrimAtPath(prim.GetPath())).GetPrimvar("displayColor").Get(),
                      np.float64)[0]
    assert np.allclose(colour, base * ao[:, None], atol=1e-5)
    # without the flag, displayColor is the file's own
    plain = tmp_path / "plain.usda"
    bake(tractor(), plain, SMALL)
    plain_stage = Usd.Stage.Open(str(plain))
    assert UsdGeom.PrimvarsAPI(plain_stage.GetPrimAtPath(prim.GetPath())).GetPrimvar("displayColor") \
        .GetInterpolation() == "constant"


def _wired(stage, mesh_prim):
    """(image path, st primvar) the mesh's bound UsdPreviewSurface reads its occlusion from."""
    subsets = UsdShade.MaterialBindingAPI(mesh_prim).GetMaterialBindSubsets()
    holder = subsets[0].GetPrim() if subsets else mesh_prim
    material = UsdShade.MaterialBindingAPI(holder).ComputeBoundMaterial()[0]
    surface = UsdShade.Shader(material.ComputeSurfaceSource()[0].GetPrim())
    source = surface.GetInput("occlusion").GetConnectedSource()
    texture = UsdShade.Shader(source[0].GetPrim())
    assert texture.GetIdAttr().Get() == "UsdUVTexture" and source[1] == "r"
    assert texture.GetInput("sourceColorSpace").Get() == "raw"
    reader = UsdShade.Shader(texture.GetInput("st").GetConnectedSource()[0].GetPrim())
    assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float2"
    return texture.GetInput("file").Get(), reader.GetInput("varname").Get()


@pytest.mark.parametrize("suffix", [".usda", ".usdz"])
def test_a_texture_bake_wires_its_images_into_each_preview_surfaces_occlusion(tmp_path, suffix, assets_dir):
    out = tmp_path / f"tractor_tex{suffix}"
    settings = SMALL.replace(texture=128)
    report = bake(tractor(), out, settings)
    expected = compute_ao(tractor(), settings).images
    stage = Usd.Stage.Open(str(out))
    for mesh in load_scene(tractor()).usd.meshes:
        prim = stage.GetPrimAtPath(mesh.path)
        file, varname = _wired(stage, prim)
        assert varname == "aobake_st"  # the kit's map1 spans tiles: a layout was generated
        st = UsdGeom.PrimvarsAPI(prim).GetPrimvar(varname)
        assert st.GetInterpolation() == "faceVarying" and st.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
        uv = np.asarray(st.ComputeFlattened())
        assert len(uv) == len(UsdGeom.Mesh(prim).GetFaceVertexIndicesAttr().Get())
        assert 0 <= uv.min() and uv.max() <= 1
        from pxr import Ar
        data = bytes(Ar.GetResolver().OpenAsset(Ar.ResolvedPath(file.resolvedPath)).GetBuffer())
        pixels = decode(data, ".png")[..., 0]
        assert np.abs(pixels - np.round(expected[0].values * 255) / 255).max() < 1e-6
    if suffix == ".usdz":
        names = zipfile.ZipFile(out).namelist()
        assert names[0] == "tractor_tex.usdc" and "tractor_tex_ao.png" in names
        assert list(report.outputs) == [str(out)] and list(tmp_path.iterdir()) == [out]
    else:
        assert (tmp_path / "tractor_tex_ao.png").is_file()
    assert problems(out) <= problems(tractor())


def test_a_flattened_output_stands_alone(tmp_path, assets_dir):
    out = tmp_path / "flat.usdc"
    bake(tractor(), out, SMALL.replace(texture=64, usd_flatten=True))
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert not layer.subLayerPaths and not layer.GetExternalReferences()
    stage = Usd.Stage.Open(str(out))
    file, _ = _wired(stage, stage.GetPrimAtPath("/tractor/tractor/geo/tractorShovel"))
    assert file.path == "./flat_ao.png" and Path(file.resolvedPath).is_file()
    red = UsdShade.Shader(stage.GetPrimAtPath("/tractor/tractor/materials/redMaterial/redTexture"))
    assert Path(red.GetInput("file").Get().resolvedPath).is_file()  # the kit's own textures, relative to it
    assert problems(out) <= problems(tractor())


def test_a_usd_input_bakes_to_gltf_too_validator_clean(tmp_path, assets_dir):
    for out, settings in ((tmp_path / "tractor.glb", SMALL), (tmp_path / "tractor_t.glb", SMALL.replace(texture=64))):
        bake(tractor(), out, settings)
        report = validate(out)[0]
        assert not errors_of(report), report["issues"]["messages"][:3]


def test_rebaking_a_usd_output_replaces_its_own_ao(tmp_path, assets_dir):
    first = tmp_path / "first.usda"
    settings = SMALL.replace(texture=64)
    bake(tractor(), first, settings)
    again = load_scene(first)
    infos = [m.occlusionTexture for m in again.document.gltf.materials]
    assert all(i is not None and i.extras.get("aobake") for i in infos)  # read back as aobake's own AO
    assert len({i.index for i in infos}) == 1  # one atlas, read by every material
    atlas = read_image(tmp_path / "first_ao.png")[..., 0]
    second = compute_ao(first, settings)  # on the layout the first bake wrote (aobake_st)
    got = np.concatenate([image.values[image.covered] for image in second.images])
    was = np.concatenate([atlas[image.covered] for image in second.images])
    # its own AO again, not multiplied into the first bake's (that would be the square where it is dark);
    # a few texels at the rim of a material's charts differ: each material is an image of its own now,
    # without the neighbours the atlas gave their bilinear taps (issue 42)
    assert np.median(np.abs(got - was)) < 1 / 255
    dark = was < 0.6
    assert dark.sum() > 50 and np.median(np.abs(got[dark] - was[dark])) < 1 / 255
    assert np.median(np.abs(was[dark] ** 2 - was[dark])) > 0.15  # what multiplying would have made


def test_high_to_low_with_a_usd_low_and_any_high(tmp_path):
    low_glb = Path(__file__).resolve().parents[1] / "samples" / "crate_low.glb"
    high = low_glb.with_name("crate_high.glb")
    low = gltf_to_usd(low_glb, tmp_path / "crate_low.usda")
    settings = DEFAULTS.replace(texture=64)
    a = compute_ao(low_glb, settings, high=high)
    b = compute_ao(low, settings, high=high)
    assert np.abs(a.images[0].values - b.images[0].values)[a.images[0].covered].max() < 1 / 255
    out = tmp_path / "crate_ao.usda"
    bake(low, out, settings, high=gltf_to_usd(high, tmp_path / "crate_high.usda"))
    assert problems(out) <= problems(low)


def test_a_folder_of_usd_scenes_bakes_each_and_a_bad_one_stops_none(tmp_path):
    samples = Path(__file__).resolve().parents[1] / "samples"
    scenes = tmp_path / "scenes"
    (scenes / "props").mkdir(parents=True)
    gltf_to_usd(samples / "blocks.glb", scenes / "blocks.usda")
    gltf_to_usd(samples / "crate_low.glb", scenes / "props" / "crate.usdc")
    (scenes / "broken.usda").write_text("#usda 1.0\ndef Mesh \"x\" {\n")
    result = CliRunner().invoke(main, ["bake", str(scenes), "-o", str(tmp_path / "out"), "--out-type", "usda",
                                       "-j", "1"])
    assert result.exit_code != 0 and "broken.usda" in result.output
    for done in (tmp_path / "out" / "blocks.usda", tmp_path / "out" / "props" / "crate.usda"):
        assert done.is_file() and problems(done) == set()
        stage = Usd.Stage.Open(str(done))
        assert any(UsdGeom.PrimvarsAPI(p).HasPrimvar("ao") for p in stage.Traverse())
    assert not (tmp_path / "out" / "broken.usda").exists()


def test_info_and_preview_read_usd(tmp_path, assets_dir):
    runner = CliRunner()
    result = runner.invoke(main, ["info", str(tractor()), "--usd-variant", "wheels=wheelRed"])
    assert result.exit_code == 0, result.output
    assert "upAxis Y, metersPerUnit 1" in result.output and "/tractor/wheel1 wheels=wheelRed" in result.output
    out = tmp_path / "t.usdz"
    bake(tractor(), out, SMALL)
    result = runner.invoke(main, ["preview", str(out), "-o", str(tmp_path / "p.png"), "--size", "64", "--json"])
    assert result.exit_code == 0 and "_OCCLUSION" in result.output, result.output


# -- bad input -------------------------------------------------------------------------------------------------

def _mesh_layer(path: Path) -> Path:
    stage = new_stage(path)
    box(stage, "/world/box", (0, 0, 0), (1, 1, 1))
    stage.GetRootLayer().Save()
    return path


@pytest.mark.parametrize("case, problem", [
    ("missing_reference", "Could not open asset"),
    ("cycle", "Cycle detected"),
    ("broken_crate", "can't be read as USD"),
    ("text_error", "can't be read as USD"),
    ("empty", "the file is empty"),
    ("no_mesh", "holds no UsdGeom.Mesh"),
])
def test_bad_stages_fail_with_the_layer_named_and_no_output(tmp_path, case, problem):
    path = tmp_path / f"{case}.usda"
    if case == "missing_reference":
        path.write_text('#usda 1.0\ndef Xform "a" (prepend references = @./gone.usda@) {}\n')
    elif case == "cycle":
        path.write_text('#usda 1.0\n(defaultPrim = "a")\ndef Xform "a" (prepend references = @./other.usda@) {}\n')
        (tmp_path / "other.usda").write_text(f'#usda 1.0\n(defaultPrim = "b")\n'
                                             f'def Xform "b" (prepend references = @./{path.name}@) {{}}\n')
    elif case == "broken_crate":
        crate = _mesh_layer(tmp_path / "good.usdc")
        path = tmp_path / "broken.usdc"
        path.write_bytes(crate.read_bytes()[:200])
    elif case == "text_error":
        path.write_text('#usda 1.0\ndef Mesh "m" {\n    point3f[] points = [(0, 0, 0\n')
    elif case == "empty":
        path.write_bytes(b"")
    else:
        stage = new_stage(path)
        UsdGeom.Xform.Define(stage, "/world/empty")
        stage.GetRootLayer().Save()
    with pytest.raises(LoadError, match=problem) as info:
        load_scene(path)
    assert str(path) in str(info.value)
    out = tmp_path / "out" / "result.usda"
    out.parent.mkdir()
    result = CliRunner().invoke(main, ["bake", str(path), str(out)])
    assert result.exit_code == 3 and str(path) in result.output and problem in result.output
    assert list(out.parent.iterdir()) == []


def test_a_usd_output_needs_a_usd_input(tmp_path):
    samples = Path(__file__).resolve().parents[1] / "samples"
    with pytest.raises(OutputError, match="a USD output is a layer over a USD input"):
        bake(samples / "blocks.glb", tmp_path / "blocks.usda")
    assert not list(tmp_path.iterdir())


def test_without_usd_core_the_error_says_what_to_install(tmp_path, monkeypatch):
    import aobake.io.usd.stage as usd

    path = _mesh_layer(tmp_path / "box.usda")
    monkeypatch.setattr(usd, "pxr_modules", lambda: None)
    with pytest.raises(LoadError, match=r"pip install 'aobake\[usd\]'"):
        load_scene(path)


def test_an_output_named_as_a_layer_the_input_reads_is_refused(tmp_path):
    """The layer a stage references is an input of the bake too: writing over it is refused, nothing written."""
    _mesh_layer(tmp_path / "part.usda")
    stage = new_stage(tmp_path / "scene.usda")
    stage.GetPrimAtPath("/world").GetReferences().AddReference("./part.usda")
    stage.GetRootLayer().Save()
    before = (tmp_path / "part.usda").read_bytes()
    with pytest.raises(OutputError, match="overwrite an input file"):
        bake(tmp_path / "scene.usda", tmp_path / "part.usda", SMALL)
    assert (tmp_path / "part.usda").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.usda", "scene.usda"]


def test_an_output_named_as_a_layer_only_a_chosen_variant_reads_is_refused(tmp_path):
    """A layer the default variant doesn't read, but the bake's --usd-variant choice does, is an input too."""
    _mesh_layer(tmp_path / "plain.usda")
    _mesh_layer(tmp_path / "fancy.usda")
    stage = new_stage(tmp_path / "scene.usda")
    prim = stage.GetPrimAtPath("/world")
    variants = prim.GetVariantSets().AddVariantSet("look")
    for name in ("plain", "fancy"):
        variants.AddVariant(name)
        variants.SetVariantSelection(name)
        with variants.GetVariantEditContext():
            stage.OverridePrim("/world/part").GetReferences().AddReference(f"./{name}.usda", "/world")
    variants.SetVariantSelection("plain")
    stage.GetRootLayer().Save()
    before = (tmp_path / "fancy.usda").read_bytes()
    with pytest.raises(OutputError, match="overwrite an input file"):
        bake(tmp_path / "scene.usda", tmp_path / "fancy.usda", SMALL, usd_variants=("look=fancy",))
    assert (tmp_path / "fancy.usda").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fancy.usda", "plain.usda", "scene.usda"]
