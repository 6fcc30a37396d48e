"""Writing the maps beside AO (``--maps bent-normal,thickness``): files, glTF wiring, vertex attributes.

- **Maps alone** (an image output): beside each AO map ``x.png``, ``x_bent.png`` and ``x_thickness.png``
  (the same bits and format as the AO: 8/16-bit PNG, or float EXR).
- **glTF texture bakes**: the bent normal map is *not* a shading normal, so it is never the material's
  normalTexture: it is a PNG beside the output (``<stem>_bent[_<material>].png``, for a .glb too) named in
  the material's ``extras.aobake.bentNormal`` = {uri, texCoord, space: opengl | directx | object}, for an
  engine's importer to pick up.  Thickness goes where glTF reads it: the material's
  ``extensions.KHR_materials_volume`` = {thicknessTexture: {index, texCoord}, thicknessFactor}, the
  thickness in the texture's G (a grey image: G = the value), thicknessFactor the thickness distance in the
  mesh's own units (the world distance over the node's scale, as the extension's thickness is given in
  the mesh's coordinate space), and ``KHR_materials_volume`` in ``extensionsUsed``.  The extension takes
  effect only with a transmission extension (the validator warns without one): where the material has
  none, ``KHR_materials_transmission`` with transmissionFactor 0 is added, which changes nothing drawn.
- **Vertex bakes** (glTF): ``_BENT_NORMAL`` (VEC3 float, unit, in the mesh's own space) and ``_THICKNESS``
  (SCALAR float in [0, 1]) on each primitive, beside the AO's encoding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.core.errors import SettingsError
from aobake.io.gltf import Document
from aobake.io.image import encode_exr, encode_png
from aobake.io.load import node_world_matrices
from aobake.io.marks import MARK
from aobake.sampling.udim import tile_name

SUFFIXES = {"bent-normal": "bent", "thickness": "thickness"}
VOLUME = "KHR_materials_volume"
TRANSMISSION = "KHR_materials_transmission"


def check_maps_output(settings, output: Path) -> None:
    """Refuse (``SettingsError``, before the bake) maps beside AO that ``output`` can't hold: a PLY has no
    place for bent normals or thickness (a vertex bake's are glTF attributes)."""
    if Path(output).suffix.lower() == ".ply" and len(settings.maps) > 1:
        raise SettingsError(f"{output}: --maps {','.join(settings.maps[1:])} are glTF vertex attributes (or maps of a "
                            f"texture bake): bake to a .glb or .gltf, or drop them")


def encoded(values: np.ndarray, suffix: str, bits: int) -> bytes:
    """A map's bytes: float EXR for ``.exr``, else a PNG of ``bits`` bits."""
    return encode_exr(values) if suffix.lower() == ".exr" else encode_png(values, bits)


def standalone_files(paths: list[Path], maps: dict, settings, ao=None) -> dict[Path, bytes]:
    """{path: bytes} of each extra map beside its group's AO map ``paths[g]``: ``<stem>_bent``,
    ``<stem>_thickness``, in the AO map's format; tiled as the AO images ``ao`` are (UDIM)."""
    files = {}
    for name, images in maps.items():
        for g, (path, image) in enumerate(zip(paths, images)):
            stem = f"{path.stem}_{SUFFIXES[name]}"
            for udim, values in (ao[g].tile_images(image.values) if ao else [(None, image.values)]):
                tile = stem if udim is None else tile_name(stem, udim, settings.udim_pattern)
                files[path.with_name(tile + path.suffix)] = encoded(values, path.suffix, settings.bit_depth)
    return files


def map_name(ao_name: str, stem: str, name: str) -> str:
    """The file stem of map ``name`` for the AO image ``ao_name`` (``<stem>_ao[_<material>]``)."""
    return f"{stem}_{SUFFIXES[name]}{ao_name[len(stem) + 3:]}"


def thickness_factor(doc: Document, part, distance: float) -> float:
    """The thickness distance in ``part``'s mesh units: the world ``distance`` over its node's scale (the cube
    root of its world matrix's determinant)."""
    if part.node is None:
        return float(distance)
    world = node_world_matrices(doc).get(part.node, np.eye(4))
    scale = abs(float(np.linalg.det(world[:3, :3]))) ** (1.0 / 3.0)
    return float(distance) / scale if scale > 0 else float(distance)


def wire_material(doc: Document, material: int, texcoord: int, bent_uri: str | None, thickness: int | None,
                  factor: float, normal_format: str) -> None:
    """Name the bent normal file ``bent_uri`` in material ``material``'s ``extras.aobake.bentNormal``, and
    texture ``thickness`` as its KHR_materials_volume thicknessTexture (thicknessFactor ``factor``)."""
    target = doc.gltf.materials[material]
    if bent_uri is not None:
        extras = dict(target.extras or {})
        mine = dict(extras.get(MARK) or {})
        mine["bentNormal"] = {"uri": bent_uri, "texCoord": int(texcoord), "space": normal_format}
        extras[MARK] = mine
        target.extras = extras
    if thickness is not None:
        extensions = dict(target.extensions or {})
        extensions[VOLUME] = {**extensions.get(VOLUME, {}), "thicknessTexture": {"index": int(thickness),
                              "texCoord": int(texcoord)}, "thicknessFactor": float(factor)}
        target.extensions = extensions
        if TRANSMISSION not in extensions and "KHR_materials_diffuse_transmission" not in extensions:
            extensions[TRANSMISSION] = {"transmissionFactor": 0.0}
        target.extensions = extensions
        used = list(doc.gltf.extensionsUsed or [])
        doc.gltf.extensionsUsed = used + [e for e in (VOLUME, TRANSMISSION) if e in extensions and e not in used]


def vertex_attributes(doc: Document, part, prim, bent: np.ndarray | None, thickness: np.ndarray | None) -> None:
    """``_BENT_NORMAL`` (world bent normals turned into the mesh's space: n_local ~ M^T n_world, as normals
    transform) and ``_THICKNESS`` on ``prim`` for ``part``'s vertices."""
    rows = slice(part.vertex_offset, part.vertex_offset + part.vertex_count)
    attrs = prim.attributes
    if bent is not None:
        linear = np.eye(3) if part.node is None else node_world_matrices(doc).get(part.node, np.eye(4))[:3, :3]
        local = bent[rows] @ linear
        length = np.linalg.norm(local, axis=1, keepdims=True)
        local = np.divide(local, length, out=np.zeros_like(local), where=length > 0)
        setattr(attrs, "_BENT_NORMAL", doc.add_accessor(local.astype(np.float32)))
    if thickness is not None:
        setattr(attrs, "_THICKNESS", doc.add_accessor(np.clip(thickness[rows], 0, 1).astype(np.float32)))
