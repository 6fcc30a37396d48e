"""The maps beside AO in a preview (``aobake preview --map bent-normal|thickness``): each part's map read as
aobake wrote it, and drawn where the render's pixels hit.

- Texture bakes: thickness from the material's ``KHR_materials_volume`` thicknessTexture (its G), the bent
  normal from the file ``extras.aobake.bentNormal.uri`` names, beside the glTF; both through the UV set
  they name.  Vertex bakes: the ``_THICKNESS`` and ``_BENT_NORMAL`` attributes.
- Drawn as stored: thickness grey (white = thick), the bent normal as its RGB (0.5 + 0.5 v: a tangent-space
  map's flat blue where it is the normal); a vertex bent normal (unit, the mesh's space) the same way.

``Texture`` (a texture as a viewer samples it) lives here, below ``tools.preview``, which reads AO and base
colour through it too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aobake.core.errors import SettingsError

MAPS = ("ao", "bent-normal", "thickness")


@dataclass(frozen=True)
class Texture:
    """A texture as a viewer samples it: pixels (H, W, C) in [0, 1], per-vertex UVs, glTF wrap modes."""

    pixels: np.ndarray
    uv: np.ndarray
    wrap: tuple[int, int] = (10497, 10497)  # REPEAT

    def sample(self, uv: np.ndarray) -> np.ndarray:
        """Bilinear (m, C) samples at glTF UVs (v down, texel centres at half-integers)."""
        from scipy.ndimage import map_coordinates

        h, w = self.pixels.shape[:2]
        coords = [uv[:, 1] * h - 0.5, uv[:, 0] * w - 0.5]
        modes = ["grid-wrap" if m == 10497 else "mirror" if m == 33648 else "nearest" for m in self.wrap[::-1]]
        if modes[0] != modes[1]:  # map_coordinates takes one mode: wrap by hand, clamp the other
            coords = [np.mod(c + 0.5, n) - 0.5 if m == "grid-wrap" else c for c, n, m in zip(coords, (h, w), modes)]
            modes = ["nearest", "nearest"]
        return np.stack([map_coordinates(self.pixels[..., c], coords, order=1, mode=modes[0])
                         for c in range(self.pixels.shape[2])], axis=1)


def map_sources(look, name: str) -> list:
    """Per part of ``look`` (``preview.Look``): (Texture or None, (n, C) vertex values or None) of map
    ``name``; ``SettingsError`` where no part has it."""
    scene = look.scene
    doc = scene.document
    out = []
    for part in scene.parts:
        found = (None, None)
        if doc is not None and part.mesh is not None:
            prim = doc.gltf.meshes[part.mesh].primitives[part.primitive]
            attribute = getattr(prim.attributes, "_THICKNESS" if name == "thickness" else "_BENT_NORMAL", None)
            material = doc.gltf.materials[prim.material] if prim.material is not None else None
            if attribute is not None:
                values = doc.accessor(attribute).astype(np.float64).reshape(part.vertex_count, -1)
                found = (None, values if name == "thickness" else 0.5 + 0.5 * values)
            elif material is not None:
                pixels, k = _material_map(doc, scene.source, material, name)
                uv = scene.part_texcoords(part, k) if pixels is not None else None
                found = (Texture(pixels, uv), None) if uv is not None else (None, None)
        out.append(found)
    if all(t is None and v is None for t, v in out):
        raise SettingsError(f"{scene.source}: has no {name} map aobake wrote (bake with --maps ao,{name})")
    return out


def _material_map(doc, source: Path, material, name: str):
    """(pixels (H, W, C) in [0, 1], texCoord) of ``material``'s map ``name``, or (None, 0)."""
    from aobake.io.image import decode, read_texture_image

    if name == "thickness":
        volume = (material.extensions or {}).get("KHR_materials_volume", {}).get("thicknessTexture")
        if volume is None:
            return None, 0
        pixels = read_texture_image(doc, volume["index"])
        return (None if pixels is None else pixels[..., [min(1, pixels.shape[2] - 1)]]), volume.get("texCoord", 0)
    bent = ((material.extras or {}).get("aobake") or {}).get("bentNormal")
    path = Path(source).parent / bent["uri"] if bent else None
    if path is None or not path.is_file():
        return None, 0
    return decode(path.read_bytes(), path.suffix), bent.get("texCoord", 0)


def map_panel(look, frame, name: str, background: float) -> np.ndarray:
    """(H, W, 3) display values of map ``name`` where ``frame`` (``preview.Frame``) hit, ``background``
    elsewhere: each hit's barycentrics found again from its position on its triangle."""
    scene = look.scene
    size = frame.hit.shape[0]
    out = np.full((size, size, 3), background)
    face = frame.face[frame.hit]
    bary = barycentrics(scene.vertices[scene.faces[face]], frame.position[frame.hit])
    out[frame.hit] = map_values(look, map_sources(look, name), face, bary, background)
    return out


def map_values(look, sources: list, face: np.ndarray, bary: np.ndarray, missing: float) -> np.ndarray:
    """(m, 3) display values in [0, 1] of a map (``sources``: ``map_sources``'s answer) at points of
    ``look``'s scene: (m,) triangles and (m, 3) barycentric weights; ``missing`` where a part has no map."""
    scene = look.scene
    corners = scene.faces[face]
    offsets = np.array([p.face_offset for p in scene.parts])
    owner = np.searchsorted(offsets, face, side="right") - 1
    values = np.full((len(face), 3), missing, np.float64)
    for k in np.unique(owner):
        rows = np.flatnonzero(owner == k)
        texture, vertex = sources[k]
        local = corners[rows] - scene.parts[k].vertex_offset
        if texture is not None:
            got = texture.sample(np.einsum("mk,mki->mi", bary[rows], texture.uv[local]))
        elif vertex is not None:
            got = np.einsum("mk,mki->mi", bary[rows], vertex[local])
        else:
            continue
        values[rows] = got[:, :3] if got.shape[1] >= 3 else np.repeat(got[:, :1], 3, axis=1)
    return np.clip(values, 0, 1)


def barycentrics(triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m, 3) barycentric weights of ``points`` on ``triangles`` (m, 3, D): in 3D, or in a UV plane (D = 2)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    det = d00 * d11 - d01 * d01
    det = np.where(np.abs(det) > 1e-300, det, 1.0)
    v = (d11 * d20 - d01 * d21) / det
    w = (d00 * d21 - d01 * d20) / det
    return np.column_stack([1 - v - w, v, w])
