"""The write stage for vertex bakes: put per-vertex AO into the output file, atomically.

glTF in -> glTF out (.glb or .gltf): the input document is edited, not
re-exported.  Per-vertex AO encodings (``BakeSettings.encoding``):

- ``color``: COLOR_0 = AO grey (float VEC3/VEC4).  Shown by every viewer, but it
  multiplies base colour, so it also darkens direct light.  An existing
  COLOR_0 is kept in the next free COLOR_n and, by default, multiplied by AO.
- ``uv``: AO in a spare TEXCOORD_n as (u, 0.5), and the material's
  occlusionTexture points at a 256x1 grey ramp with a linear, clamped sampler
  on that set: standards-clean, indirect light only.  Replaces an existing
  occlusionTexture of those materials (reported).
- ``attribute``: ``_OCCLUSION`` float SCALAR: exact, for pipelines; viewers ignore it.

A mesh used by several nodes gets one copy per extra node (the new mesh shares
every accessor but the AO one), because each instance sees different
surroundings.  New data goes into one new buffer (.gltf: ``<stem>.aobake.bin``
beside the output; .glb: appended to the binary chunk).  Files are written to
temporaries in the output folder and renamed only when all are complete.

Other input -> .glb/.gltf built from the world-space scene, or .ply with vertex
colours (uchar RGBA) and a float ``ao`` property.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pygltflib

from aobake.core.errors import OutputError
from aobake.core.settings import BakeSettings
from aobake.io.files import Written, commit_files, external_files
from aobake.io.gltf import Document
from aobake.io.gltf_write import document_from_scene, gltf_files
from aobake.io.marks import mark_colors, marked, occlusion_mark, own_colors, restore_occlusion
from aobake.io.scene import Scene
from aobake.output.extramaps import vertex_attributes

RAMP_WIDTH = 256
RAMP_NAME = "aobake_ao_ramp"  # the uv encoding's ramp texture and image


def write_output(scene: Scene, ao: np.ndarray, output: Path, settings: BakeSettings,
                 normals: np.ndarray | None = None, bent: np.ndarray | None = None,
                 thickness: np.ndarray | None = None) -> Written:
    """Write per-vertex ``ao`` (V,) for ``scene`` to ``output``; returns what was written.  ``bent`` (V, 3)
    world bent normals and ``thickness`` (V,): attributes beside it (``output.extramaps``; glTF only)."""
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix == ".ply":
        return commit_files({output: _ply_bytes(scene, ao)}, (), (), [scene.source])
    if scene.document is not None:
        doc, parts = copy.deepcopy(scene.document), scene.parts  # the loaded document stays as read
    else:
        doc, parts = document_from_scene(scene, normals)
    changes, warnings = encode_vertex_ao(doc, parts, ao, settings, bent, thickness)
    files, extra_warnings = gltf_files(doc, scene.source, output, compress=settings.compress)
    protected = [scene.source] + external_files(scene.document, scene.source)
    return commit_files(files, tuple(changes), tuple(warnings) + tuple(extra_warnings), protected)


# -- glTF encodings ----------------------------------------------------------

def encode_vertex_ao(doc: Document, parts, ao: np.ndarray, settings: BakeSettings, bent: np.ndarray | None = None,
                     thickness: np.ndarray | None = None):
    """Add AO (and ``bent``, ``thickness``, when given) for every part (glTF node/mesh/primitive) to ``doc``;
    returns (changes, warnings)."""
    gltf = doc.gltf
    changes: list[str] = []
    warnings: list[str] = []
    mesh_owner: dict[int, int] = {}    # original mesh -> first node that keeps it
    node_mesh: dict[int, int] = {}     # node -> mesh index it uses after instancing copies
    for part in parts:
        if part.node in node_mesh:
            continue
        if part.mesh not in mesh_owner:
            mesh_owner[part.mesh] = part.node
            node_mesh[part.node] = part.mesh
        else:
            clone = copy.deepcopy(gltf.meshes[part.mesh])
            clone.name = f"{clone.name or 'mesh'}.ao{len(gltf.meshes)}"
            gltf.meshes.append(clone)
            gltf.nodes[part.node].mesh = len(gltf.meshes) - 1
            node_mesh[part.node] = len(gltf.meshes) - 1
            changes.append(f"node {part.node} now uses mesh {len(gltf.meshes) - 1}, a copy of instanced "
                           f"mesh {part.mesh} (shares all accessors but AO)")
    ramp = None
    material_variants: dict[tuple[int | None, int], int] = {}
    earlier = earlier_bakes(doc)
    if settings.encoding != "uv":  # an earlier texture bake's AO maps would darken these twice
        for m in sorted({gltf.meshes[p.mesh].primitives[p.primitive].material for p in parts} & earlier):
            restore_occlusion(doc, m)
            changes.append(f"material {m} {gltf.materials[m].name or ''}: the AO map of an earlier aobake bake "
                           f"removed (vertex AO replaces it)".replace("  ", " "))
    for part in parts:
        values = np.clip(ao[part.vertex_offset: part.vertex_offset + part.vertex_count], 0, 1).astype(np.float32)
        prim = gltf.meshes[node_mesh[part.node]].primitives[part.primitive]
        attrs = prim.attributes
        vertex_attributes(doc, part, prim, bent, thickness)
        if settings.encoding == "attribute":  # (an earlier bake's written over where it fits: the same bytes)
            setattr(attrs, "_OCCLUSION", doc.put_accessor(values, getattr(attrs, "_OCCLUSION", None)))
        elif settings.encoding == "color":
            _encode_color(doc, part, prim, values, settings, warnings)
        else:
            if ramp is None:
                ramp = _ramp_texture(doc)
            k = _ramp_set(doc, prim, ramp, part.texcoords)
            u = (values * (RAMP_WIDTH - 1) + 0.5) / RAMP_WIDTH
            uv = np.column_stack([u, np.full_like(u, 0.5)]).astype(np.float32)
            setattr(attrs, f"TEXCOORD_{k}", doc.put_accessor(uv, getattr(attrs, f"TEXCOORD_{k}", None)))
            key = (prim.material, k)
            if key not in material_variants:
                quiet = replaced_earlier(doc, prim.material, earlier, changes)
                material_variants[key] = occlusion_material(doc, prim.material, ramp, k, material_variants,
                                                            changes, [] if quiet else warnings)
                marked(gltf.materials[material_variants[key]].occlusionTexture)
            prim.material = material_variants[key]
    changes.append(f"vertex AO written as {settings.encoding} on {len(parts)} primitive instance(s)")
    changes += [f"vertex {name} written as {attr}" for name, attr, values in
                (("bent normals", "_BENT_NORMAL", bent), ("thickness", "_THICKNESS", thickness)) if values is not None]
    give_plain_materials(doc, changes)
    return changes, warnings


def _encode_color(doc, part, prim, values, settings, warnings):
    """COLOR_0 = AO, or the file's own colours times AO (kept as they were in the next free COLOR_n), marked
    as aobake's (``io.marks``): a re-bake replaces its own AO, multiplying into the file's colours again."""
    attrs = prim.attributes
    own, original = own_colors(prim)
    existing = getattr(attrs, original, None) if own and original else None if own else getattr(attrs, "COLOR_0", None)
    earlier = attrs.COLOR_0 if own else None  # an earlier bake's AO: written over where it fits (the same bytes)
    if existing is None:
        setattr(attrs, "COLOR_0", doc.put_accessor(np.repeat(values[:, None], 3, axis=1), earlier))
        mark_colors(prim)
        return
    if settings.existing_color == "error":
        raise OutputError(f"{part.name} already has COLOR_0; set existing_color to 'multiply' or 'replace' "
                          f"(--existing-color), or use another --encoding")
    old = doc.accessor(existing).astype(np.float64)
    free = original
    if free is None:
        k = 1
        while getattr(attrs, f"COLOR_{k}", None) is not None:
            k += 1
        free = f"COLOR_{k}"
        setattr(attrs, free, existing)
    rgb = old[:, :3] * values[:, None] if settings.existing_color == "multiply" else \
        np.repeat(values[:, None], 3, axis=1)
    new = np.column_stack([rgb, old[:, 3]]) if old.shape[1] == 4 else rgb
    setattr(attrs, "COLOR_0", doc.put_accessor(new.astype(np.float32), earlier))
    mark_colors(prim, free)
    warnings.append(f"{part.name}: existing COLOR_0 {settings.existing_color}d with AO; "
                    f"the original is kept as {free}" + (" (an earlier aobake bake's AO replaced)" if own else ""))


def _ramp_texture(doc: Document) -> int:
    """The grey ramp the uv encoding reads AO from: an earlier bake's (its texture and image named
    ``aobake_ao_ramp``), else a new one."""
    for t, texture in enumerate(doc.gltf.textures):
        source = texture.source
        if texture.name == RAMP_NAME and source is not None and 0 <= source < len(doc.gltf.images) and \
                doc.gltf.images[source].name == RAMP_NAME:
            return t
    return _add_ramp_texture(doc)


def _ramp_set(doc: Document, prim, ramp: int, sets: int) -> int:
    """The TEXCOORD set of ``prim`` that carries its AO on the ramp: the one an earlier bake wrote (its
    material's occlusionTexture, aobake's, reads the ramp on it), else the next free one (``sets``)."""
    material = doc.gltf.materials[prim.material] if prim.material is not None else None
    info = material.occlusionTexture if material is not None else None
    if occlusion_mark(info) is not None and info.index == ramp and \
            getattr(prim.attributes, f"TEXCOORD_{info.texCoord or 0}", None) is not None:
        return int(info.texCoord or 0)
    return sets


def _add_ramp_texture(doc: Document) -> int:
    from aobake.io.image import encode_png

    ramp = (np.arange(RAMP_WIDTH, dtype=np.float64) / (RAMP_WIDTH - 1))[None, :]
    view = doc.add_buffer_view(encode_png(ramp, bits=8), target=None)
    gltf = doc.gltf
    gltf.images.append(pygltflib.Image(bufferView=view, mimeType="image/png", name=RAMP_NAME))
    gltf.samplers.append(pygltflib.Sampler(magFilter=9729, minFilter=9729, wrapS=33071, wrapT=33071))
    gltf.textures.append(pygltflib.Texture(source=len(gltf.images) - 1, sampler=len(gltf.samplers) - 1,
                                           name=RAMP_NAME))
    return len(gltf.textures) - 1


PLAIN_NAME = "aobake plain white"


def plain_material() -> pygltflib.Material:
    """A plain white dielectric (metallic 0, roughness 1): what a primitive without a material gets, so that
    its AO shows (glTF's default material is metallic 1, black under most viewers' lights)."""
    return pygltflib.Material(name=PLAIN_NAME, pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0))


def give_plain_materials(doc: Document, changes: list[str]) -> None:
    """Every triangle primitive of ``doc`` without a material gets one plain white dielectric (shared)."""
    gltf = doc.gltf
    bare = [prim for mesh in gltf.meshes for prim in mesh.primitives
            if prim.material is None and prim.mode in (None, 4, 5, 6)]
    if not bare:
        return
    gltf.materials.append(plain_material())
    for prim in bare:
        prim.material = len(gltf.materials) - 1
    changes.append(f"{len(bare)} primitive(s) without a material got a plain white dielectric (metallic 0, "
                   f"roughness 1), so the AO shows: glTF's default material is metallic")


def earlier_bakes(doc) -> set[int]:
    """The materials whose occlusionTexture is aobake's own AO from an earlier bake (``io.marks``), read
    before the writer edits any: theirs is replaced without a warning (``replaced_earlier`` says so)."""
    if doc is None:
        return set()
    return {i for i, m in enumerate(doc.gltf.materials) if occlusion_mark(m.occlusionTexture) is not None}


def replaced_earlier(doc, material, earlier: set[int], changes: list) -> bool:
    """Whether ``material`` is one of ``earlier``; if so, the change says its old AO was replaced."""
    if material not in earlier:
        return False
    changes.append(f"material {material} {doc.gltf.materials[material].name or ''}: the AO of an earlier "
                   f"aobake bake replaced (not multiplied into)".replace("  ", " "))
    return True


def occlusion_material(doc, material, texture, texcoord, variants, changes, warnings) -> int:
    """The material index whose occlusionTexture is ``texture`` on ``texcoord``, made from ``material``.

    A material that primitives need on two different UV sets is copied for the second.
    """
    gltf = doc.gltf
    if material is None:
        base = plain_material()
    else:
        base = gltf.materials[material]
    used_by_other_set = any(m == material for (m, k) in variants if k != texcoord)
    if material is not None and not used_by_other_set:
        target_index, target = material, base
    else:
        target = copy.deepcopy(base)
        target.name = f"{base.name or 'material'}.ao{texcoord}"
        gltf.materials.append(target)
        target_index = len(gltf.materials) - 1
        if material is not None:
            changes.append(f"material {material} copied to {target_index} for primitives whose AO is on "
                           f"TEXCOORD_{texcoord}")
        else:
            changes.append(f"primitives without a material got material {target_index}, a plain white dielectric "
                           f"(metallic 0, roughness 1) carrying the AO: glTF's default material is metallic")
    if target.occlusionTexture is not None and material is not None and not used_by_other_set:
        warnings.append(f"material {material} {base.name or ''}: its occlusionTexture was replaced by the baked AO")
    target.occlusionTexture = pygltflib.OcclusionTextureInfo(index=texture, texCoord=texcoord)
    return target_index


def _ply_bytes(scene: Scene, ao: np.ndarray) -> bytes:
    import trimesh

    grey = np.round(np.clip(ao, 0, 1) * 255).astype(np.uint8)
    colours = np.column_stack([grey, grey, grey, np.full_like(grey, 255)])
    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    mesh.visual.vertex_colors = colours
    mesh.vertex_attributes["ao"] = np.clip(ao, 0, 1).astype(np.float32)
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary")
