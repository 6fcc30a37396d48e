"""A USD material as the baker reads it: its UsdPreviewSurface's values as a glTF material, and the occlusion
map it reads (an artist's, or aobake's own from an earlier bake)."""

from __future__ import annotations

import pygltflib


def preview_material(stage, path: str | None) -> pygltflib.Material:
    """A glTF material standing for a USD material: its UsdPreviewSurface's diffuse colour, opacity (below 1,
    or an opacity map: alpha-blended), metallic and roughness values; a plain white dielectric otherwise."""
    from pxr import UsdShade

    colour, opacity, metallic, roughness, blend = [1.0, 1.0, 1.0], 1.0, 0.0, 1.0, False
    surface = None
    if path is not None:
        material = UsdShade.Material(stage.GetPrimAtPath(path))
        surface = preview_surface(material)
    if surface is not None:
        def value(name, default):
            given = surface.GetInput(name)
            if not given:
                return default, False
            if given.HasConnectedSource():
                return default, True
            got = given.Get()
            return (default if got is None else got), False

        c, _ = value("diffuseColor", (0.18, 0.18, 0.18))
        colour = [min(max(float(x), 0.0), 1.0) for x in c][:3]
        opacity, mapped = value("opacity", 1.0)
        blend = mapped or float(opacity) < 1.0
        metallic = float(value("metallic", 0.0)[0])
        roughness = float(value("roughness", 0.5)[0])
    return pygltflib.Material(
        name=path, alphaMode="BLEND" if blend else None,
        pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
            baseColorFactor=colour + [min(max(float(opacity), 0.0), 1.0)],
            metallicFactor=min(max(metallic, 0.0), 1.0), roughnessFactor=min(max(roughness, 0.0), 1.0)))


def occlusion_map(stage, path: str | None):
    """(image bytes, st primvar name, aobake's own, resolved path) of the UsdUVTexture a material's UsdPreviewSurface reads
    its occlusion from, or None: none, not a PNG or JPEG image, or no primvar reader on its st."""
    from pxr import Ar, UsdShade

    surface = preview_surface(UsdShade.Material(stage.GetPrimAtPath(path))) if path else None
    occlusion = surface.GetInput("occlusion") if surface is not None else None
    if not occlusion or not occlusion.HasConnectedSource():
        return None
    texture = UsdShade.Shader(occlusion.GetConnectedSource()[0].GetPrim())
    file = texture.GetInput("file").Get() if texture.GetInput("file") else None
    st = texture.GetInput("st")
    if texture.GetIdAttr().Get() != "UsdUVTexture" or file is None or not file.resolvedPath or \
            not st or not st.HasConnectedSource():
        return None
    reader = UsdShade.Shader(st.GetConnectedSource()[0].GetPrim())
    varname = reader.GetInput("varname").Get() if reader.GetInput("varname") else None
    asset = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(file.resolvedPath))
    data = bytes(asset.GetBuffer()) if asset else b""
    if not varname or not (data[:4] == b"\x89PNG" or data[:3] == b"\xff\xd8\xff"):
        return None
    return data, str(varname), texture.GetPrim().GetName() == "aobake_occlusion", str(file.resolvedPath)


def preview_surface(material):
    """The UsdPreviewSurface shader a material's surface output reads, or None."""
    from pxr import UsdShade

    if not material:
        return None
    source = material.ComputeSurfaceSource()
    shader = source[0] if isinstance(source, tuple) else source
    if not shader or UsdShade.Shader(shader.GetPrim()).GetIdAttr().Get() != "UsdPreviewSurface":
        return None
    return UsdShade.Shader(shader.GetPrim())
