"""A USD texture bake's images and wiring (``output.usd`` writes the layer around them): each AO image beside
the layer (and in ``tmp``, for packaging), read by a ``UsdUVTexture`` through a ``UsdPrimvarReader_float2`` of
the baked st set, connected to each bound UsdPreviewSurface's ``inputs:occlusion``; a generated layout as
``primvars:aobake_st``; a material of its own for a mesh without one.  A UDIM image is one file per tile,
``name.1001.png``, read through the ``name.<UDIM>.png`` path UsdUVTexture resolves tile by tile (USD knows
only Mari's token: ``--udim-pattern mudbox`` is written as Mari's names, and said)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from aobake.io.image import encode_exr, encode_png
from aobake.io.usd import UsdMesh
from aobake.io.usd.materials import preview_surface
from aobake.output.extramaps import map_name
from aobake.output.texture import image_names
from aobake.sampling.udim import tile_name

UV_NAME = "aobake_st"


def texture_files(stage, scene, plan, images, maps, output, tmp, settings, changes, warnings) -> dict:
    """The images (written into ``tmp`` too, for packaging) and the wiring; returns {final path: bytes}."""
    source = scene.usd
    files: dict[Path, bytes] = {}
    names = image_names(output, plan)
    parts_of = mesh_parts(scene)
    ext = ".exr" if settings.image_format == "exr" else ".png"
    uv_written: set[int] = set()
    if settings.udim_pattern != "mari" and any(g.tiles for g in plan.groups):
        warnings.append("--udim-pattern mudbox: USD resolves only Mari's <UDIM> token: the tiles are named "
                        "name.1001.png")
    for g, (group, image, name) in enumerate(zip(plan.groups, images, names)):
        _put_tiles(files, tmp, output, name, ext, image, image.values, settings)
        extra = {}
        for key, images_of in maps.items():
            file = map_name(name, output.stem, key)
            _put_tiles(files, tmp, output, file, ext, image, images_of[g].values, settings)
            extra["bentNormal" if key == "bent-normal" else "thickness"] = "./" + _file(file, ext, image)
        wired: dict[str, str] = {}
        for i in group.parts:
            part = scene.parts[i]
            mesh = source.meshes[part.mesh]
            if mesh.instancer:
                continue
            record = mesh.primitives[part.primitive]
            if group.texcoord is not None:
                uv_name = mesh.uv_names[group.texcoord]
            else:
                uv_name = UV_NAME
                if part.mesh not in uv_written:
                    uv_written.add(part.mesh)
                    _write_layout(stage, mesh, parts_of[part.mesh], plan, scene, warnings)
            target = record.material
            if target is None:
                target = _own_material(stage, source, mesh, record)
                changes.append(f"{record.subset or mesh.path}: no material; bound a UsdPreviewSurface of its own, "
                               f"{target}, to show the AO")
            if target in wired:
                if wired[target] != uv_name:
                    warnings.append(f"{target}: its meshes carry the bake on different st sets ({wired[target]}, "
                                    f"{uv_name}); the material reads {wired[target]}")
                continue
            wired[target] = uv_name
            _wire(stage, target, "./" + _file(name, ext, image), uv_name, group.texcoord is None, extra, warnings)
        how = "a generated layout (primvars:aobake_st)" if group.texcoord is None else "its own st set"
        tiles = f" (UDIM tiles {', '.join(map(str, group.tiles))})" if group.tiles else ""
        changes.append(f"{group.name}: {group.width // max(len(group.tiles), 1)}x{group.height} AO image "
                       f"{_file(name, ext, image)}{tiles} on {how}, wired into the occlusion input of {len(wired)} "
                       f"material(s)")
        if extra:
            changes.append(f"{group.name}: {', '.join(f'{k} {v[2:]}' for k, v in extra.items())} beside it, named "
                           f"in the material's customData (UsdPreviewSurface has no input for them)")
    return files


def _file(name: str, ext: str, image) -> str:
    """The file a material reads: ``name.png``, or a UDIM image's ``name.<UDIM>.png``."""
    return (tile_name(name, None, "mari") if image.tiles else name) + ext


def _put_tiles(files: dict, tmp: Path, output: Path, name: str, ext: str, image, values, settings) -> None:
    """``values`` laid out as ``image`` is: one file, or one per UDIM tile (Mari's names)."""
    for udim, tile in image.tile_images(values):
        data = encode_exr(tile) if ext == ".exr" else encode_png(tile, settings.bit_depth)
        _put(files, tmp, output, (name if udim is None else tile_name(name, udim, "mari")) + ext, data)


def _put(files: dict, tmp: Path, output: Path, name: str, data: bytes) -> None:
    (tmp / name).write_bytes(data)
    if output.suffix.lower() != ".usdz":
        files[output.parent / name] = data


def _write_layout(stage, mesh: UsdMesh, parts, plan, scene, warnings) -> None:
    """A generated layout as ``primvars:aobake_st``, faceVarying, indexed by corner (v up, as USD's st)."""
    from pxr import Sdf, UsdGeom, Vt

    uvs, index = [], np.zeros(mesh.corners, np.int64)
    seen = np.zeros(mesh.corners, bool)
    split = 0
    offset = 0
    for part in parts:
        layout = plan.layouts[scene.parts.index(part)]
        record = mesh.primitives[part.primitive]
        if layout is None:
            continue
        rows = layout.faces + offset  # (T, 3) rows of the layout's UVs, triangle by triangle, in glTF order
        corners = record.triangles
        again = seen[corners] & (index[corners] != rows)
        if again.any():  # a polygon whose triangles xatlas put in two charts: its corners keep the first UV
            same = np.isclose(np.concatenate(uvs + [layout.uv])[index[corners][again]],
                              np.concatenate(uvs + [layout.uv])[rows[again]]).all(axis=1)
            split += int((~same).sum())
        fresh = ~seen[corners]
        index[corners[fresh]] = rows[fresh]
        seen[corners] = True
        uvs.append(layout.uv)
        offset += len(layout.uv)
    if split:
        warnings.append(f"{mesh.path}: {split} polygon corner(s) lie on two charts of the generated layout; they "
                        f"keep the first (triangulate the mesh, or give it UVs, for a clean map there)")
    uv = np.concatenate(uvs)
    primvar = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(mesh.path)).CreatePrimvar(
        UV_NAME, Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    primvar.Set(usd_array(Sdf.ValueTypeNames.TexCoord2fArray, np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])))
    primvar.SetIndices(Vt.IntArray.FromNumpy(index.astype(np.int32)))


def _own_material(stage, source, mesh: UsdMesh, record) -> str:
    """A plain white UsdPreviewSurface material for a mesh (or subset) without one, bound in the layer."""
    from pxr import Sdf, UsdShade

    root = source.default_prim or "/aobake"
    base = f"{root}/aobake_materials"
    path = Sdf.Path(f"{base}/ao_{re.sub(r'[^A-Za-z0-9_]', '_', (record.subset or mesh.path).strip('/'))}")
    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, path.AppendChild("surface"))
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((1.0, 1.0, 1.0))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    where = stage.GetPrimAtPath(record.subset or mesh.path)
    UsdShade.MaterialBindingAPI.Apply(where).Bind(material)
    return str(path)


def _wire(stage, path: str, file: str, uv_name: str, clamp: bool, extra: dict, warnings) -> None:
    """``file`` read on ``uv_name`` into the occlusion input of the UsdPreviewSurface of material ``path``."""
    from pxr import Sdf, UsdShade

    material = UsdShade.Material(stage.GetPrimAtPath(path))
    surface = preview_surface(material)
    for key, value in extra.items():
        material.GetPrim().SetCustomDataByKey(f"aobake:{key}", value)
    if surface is None:
        warnings.append(f"{path}: no UsdPreviewSurface reads its surface output: the AO image {file[2:]} is written "
                        f"but not wired")
        return
    base = Sdf.Path(path)
    reader = UsdShade.Shader.Define(stage, base.AppendChild("aobake_st"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set(uv_name)
    reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    texture = UsdShade.Shader.Define(stage, base.AppendChild("aobake_occlusion"))
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
    texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("raw")
    wrap = "clamp" if clamp else "repeat"
    texture.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(wrap)
    texture.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(wrap)
    texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
    texture.CreateOutput("r", Sdf.ValueTypeNames.Float)
    occlusion = surface.GetInput("occlusion")
    if occlusion and (occlusion.HasConnectedSource() or occlusion.Get() not in (None, 1.0)):
        warnings.append(f"{path}: its occlusion input was {'connected' if occlusion.HasConnectedSource() else 'set'};"
                        f" the baked AO replaces it in the layer")
    surface.CreateInput("occlusion", Sdf.ValueTypeNames.Float).ConnectToSource(texture.ConnectableAPI(), "r")


def usd_array(kind, values: np.ndarray):
    from pxr import Sdf, Vt

    values = np.ascontiguousarray(values, np.float32)
    if kind == Sdf.ValueTypeNames.FloatArray:
        return Vt.FloatArray.FromNumpy(values)
    if kind == Sdf.ValueTypeNames.TexCoord2fArray:
        return Vt.Vec2fArray.FromNumpy(values)
    return Vt.Vec3fArray.FromNumpy(values)


def mesh_parts(scene) -> dict[int, list]:
    """{glTF mesh (= UsdMesh) index: its parts, by primitive}."""
    out: dict[int, list] = {}
    for part in scene.parts:
        out.setdefault(part.mesh, []).append(part)
    return out
