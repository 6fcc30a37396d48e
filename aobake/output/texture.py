"""Stage 5 of a texture bake: AO images into the glTF, wired as each material's occlusionTexture.

- One image per ``uv.MapGroup`` (a material on its own UVs, or the generated
  atlas), named ``<output stem>_ao.png`` when there is one, else
  ``<output stem>_ao_<material>.png`` / ``<output stem>_ao_atlas.png``.  In a
  .glb it is embedded; in a .gltf it is a file beside the output.  Values are linear.
- ``image_format = "exr"``: a 32-bit float ``.exr`` is written beside the
  output as well, and the glTF names a 16-bit PNG copy (core glTF images are
  PNG or JPEG only).
- Existing UVs: the material's occlusionTexture names that set.  A generated
  layout goes into the next free TEXCOORD_n of each primitive; because xatlas
  splits vertices at seams, every attribute (positions, normals, tangents,
  other UV sets, colours, joints, weights), every morph-target delta and the
  indices are rebuilt through its vertex map, so the asset renders, skins and
  morphs as before.  A material needed on two different sets is copied.
- ``pack_orm``: AO replaces R of the material's metallicRoughness image (G
  roughness and B metallic kept) in a new image that both the
  metallicRoughness and occlusion textures then name.
- An occlusionTexture the material already had is multiplied into the AO (``existing``,
  ``--existing-occlusion multiply``, the default), or replaced, with a warning.  aobake's own AO from an
  earlier bake is replaced, never multiplied into: every occlusionTexture it wires is marked (``io.marks``).
- A re-bake of aobake's own output writes its image over the earlier one (``_earlier_texture``), on the
  layout the earlier bake generated (``uv.MapGroup.sets``): the same settings write the same bytes.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pygltflib

from aobake.io.gltf import ELEMENT_ARRAY_BUFFER, Document
from aobake.io.image import encode_exr, encode_png, read_texture_image
from aobake.io.marks import marked, occlusion_mark, restore_colors
from aobake.io.scene import Scene
from aobake.core.settings import BakeSettings
from aobake.sampling.texels import AoImage
from aobake.sampling.layout import PartLayout
from aobake.sampling.uv import UvPlan, existing_occlusion
from aobake.io.files import Written, commit_files, external_files
from aobake.io.gltf_write import document_from_scene, gltf_files
from aobake.output.existing import multiplied, with_artist_maps
from aobake.output.extramaps import map_name, thickness_factor, wire_material
from aobake.output.pack import packed_file
from aobake.output.vertex import earlier_bakes, give_plain_materials, occlusion_material, replaced_earlier

# Linear filtering with mipmaps.  A generated atlas is clamped (it never repeats);
# an image on the asset's own UVs repeats, as its UVs were read modulo the tile.
LINEAR, LINEAR_MIPMAP_LINEAR, CLAMP_TO_EDGE, REPEAT = 9729, 9987, 33071, 10497


def write_texture_output(scene: Scene, plan: UvPlan, images: tuple[AoImage, ...], output: Path,
                         settings: BakeSettings, normals: np.ndarray | None = None, maps: dict | None = None,
                         distance: float = 1.0) -> Written:
    """Write the AO ``images`` of ``plan`` into a copy of the scene's glTF at ``output``; ``maps``: the images
    beside AO ({name: one per group}, ``output.extramaps``), ``distance`` the thickness distance."""
    files, changes, warnings, protected = texture_files(scene, plan, images, output, settings, normals,
                                                        maps=maps, distance=distance)
    return commit_files(files, changes, warnings, protected)


def texture_files(scene: Scene, plan: UvPlan, images: tuple[AoImage, ...], output: Path, settings: BakeSettings,
                  normals: np.ndarray | None = None, products: list | None = None, maps: dict | None = None,
                  distance: float = 1.0) -> tuple[dict, tuple, tuple, list]:
    """What ``write_texture_output`` writes: (files, changes, warnings, the inputs it must not overwrite).
    ``products``: ``existing.multiplied``'s for these images, if the caller has them."""
    maps = maps or {}
    output = Path(output)
    if scene.document is not None:
        doc, parts = copy.deepcopy(scene.document), scene.parts
    else:
        doc, parts = document_from_scene(scene, normals)
    is_glb = output.suffix.lower() == ".glb"
    changes: list[str] = []
    warnings: list[str] = []
    new_files: dict[Path, bytes] = {}
    variants: dict = {}
    rebuilt: dict = {}   # source primitive -> the TEXCOORD set its generated layout went to
    names = image_names(output, plan)
    samplers: dict[int, int] = {}
    earlier = earlier_bakes(doc)
    products = multiplied(scene, plan, images, settings) if products is None else products
    images = with_artist_maps(images, products)
    kept = {m for p in products if p is not None for m in p.materials}  # their maps live on in the product
    for product in products:
        changes.extend(product.notes if product is not None else ())
        warnings.extend(product.warnings if product is not None else ())
    for g, (group, image, name, product) in enumerate(zip(plan.groups, images, names, products)):
        if settings.image_format == "exr":
            new_files[output.parent / f"{name}.exr"] = encode_exr(image.values)
        bits = 16 if settings.image_format == "exr" else settings.bit_depth
        pixels, orm = image.values, None
        if group.pack_orm:
            orm = doc.gltf.materials[group.material].pbrMetallicRoughness.metallicRoughnessTexture
            pixels = _packed(doc, orm.index, image.values)
        wrap = CLAMP_TO_EDGE if group.texcoord is None else REPEAT
        own = _earlier_texture(doc, group, wrap)
        if own is not None and wrap not in samplers:
            samplers[wrap] = doc.gltf.textures[own].sampler
        if wrap not in samplers:
            doc.gltf.samplers.append(pygltflib.Sampler(magFilter=LINEAR, minFilter=LINEAR_MIPMAP_LINEAR,
                                                       wrapS=wrap, wrapT=wrap))
            samplers[wrap] = len(doc.gltf.samplers) - 1
        png = product.orm if product is not None and product.orm is not None and orm is None else \
            encode_png(pixels, bits)
        texture = _rewritten(doc, own, png, f"{name}.png", is_glb, output, new_files)
        if texture is None:
            texture = _add_image(doc, png, f"{name}.png", is_glb, output, new_files, samplers[wrap])
        bent_uri = thick = None
        if "bent-normal" in maps:  # a file beside the output, named in the material (never its normalTexture)
            bent_uri = f"{map_name(name, output.stem, 'bent-normal')}.png"
            new_files[output.parent / bent_uri] = encode_png(maps["bent-normal"][g].values, bits)
            changes.append(f"{group.name}: bent normal map {bent_uri} ({settings.normal_format}), named in the "
                           f"material's extras.aobake.bentNormal")
        if "thickness" in maps:
            thick = _add_image(doc, encode_png(maps["thickness"][g].values, bits),
                               f"{map_name(name, output.stem, 'thickness')}.png", is_glb, output, new_files,
                               samplers[wrap])
            changes.append(f"{group.name}: thickness map as KHR_materials_volume's thicknessTexture "
                           f"(thickness distance {distance:.4g} world units)")
        for key in maps if settings.image_format == "exr" else ():  # float copies beside, as AO's
            new_files[output.parent / f"{map_name(name, output.stem, key)}.exr"] = encode_exr(maps[key][g].values)
        done = set()
        for i in group.parts:
            part = parts[i]
            key = (part.mesh, part.primitive)
            if key in done:
                continue  # another instance of a primitive already wired
            done.add(key)
            prim = doc.gltf.meshes[part.mesh].primitives[part.primitive]
            if restore_colors(prim):  # an earlier vertex bake's AO in COLOR_0 would darken it twice
                changes.append(f"mesh {part.mesh} primitive {part.primitive}: the vertex AO of an earlier aobake "
                               f"bake removed from COLOR_0 (the AO map replaces it)")
            if group.texcoord is not None:
                k = group.texcoord
            elif group.sets is not None:  # an atlas an earlier bake generated: the set that holds it
                k = group.sets[group.materials.index(part.material)]
            else:
                k = rebuilt[key] = rebuild_primitive(doc, prim, plan.layouts[i])
            if (prim.material, k) not in variants:
                quiet = prim.material in kept or replaced_earlier(doc, prim.material, earlier, changes)
                variants[(prim.material, k)] = occlusion_material(doc, prim.material, texture, k, variants,
                                                                  changes, [] if quiet else warnings)
                marked(doc.gltf.materials[variants[(prim.material, k)]].occlusionTexture,
                       existing_occlusion(scene, prim.material) if prim.material in kept else None,
                       generated=group.texcoord is None)
                if bent_uri or thick is not None:
                    wire_material(doc, variants[(prim.material, k)], k, bent_uri, thick,
                                  thickness_factor(doc, part, distance), settings.normal_format)
                if orm is not None:
                    target = doc.gltf.materials[variants[(prim.material, k)]]
                    target.pbrMetallicRoughness.metallicRoughnessTexture.index = texture
            prim.material = variants[(prim.material, k)]
        how = f"TEXCOORD_{group.texcoord}" if group.texcoord is not None else "a generated layout" \
            if group.sets is None else "the layout an earlier bake generated"
        changes.append(f"{group.name}: {group.width}x{group.height} AO " +
                       ("packed into R of its metallicRoughness image " if orm is not None else "image ") +
                       f"{name}.png on {how} ({'; '.join(group.reasons)})")
    for key, k in rebuilt.items():
        changes.append(f"mesh {key[0]} primitive {key[1]}: vertices split at UV seams and every attribute "
                       f"rebuilt; new UVs in TEXCOORD_{k}")
    give_plain_materials(doc, changes)
    files, extra_warnings = gltf_files(doc, scene.source, output, new_files, settings.compress)
    protected = [scene.source] + external_files(scene.document, scene.source)
    if settings.pack_into is not None:  # the packed copy, beside the glTF with the other images
        packed = packed_file(plan, images, output, settings, maps_only=False)
        files.update(packed)
        protected.append(Path(settings.pack_into))
        changes.append(f"AO written into {settings.channel.upper()} of a copy of {Path(settings.pack_into).name}: "
                       f"{next(iter(packed)).name} (its other channels kept)")
    return files, tuple(changes), tuple(warnings) + tuple(extra_warnings), protected


def image_names(output: Path, plan: UvPlan) -> list[str]:
    """File stems of the AO images: ``<stem>_ao`` for one image, else ``<stem>_ao_<material>``."""
    stem = Path(output).stem
    if len(plan.groups) == 1:
        return [f"{stem}_ao"]
    names, seen = [], set()
    for g, group in enumerate(plan.groups):
        if group.texcoord is None:
            label = "atlas"
        elif group.material is None:
            label = "nomaterial"
        else:
            label = group.name.split(" ", 2)[-1].strip("'")
        slug = re.sub(r"[^A-Za-z0-9_-]+", "_", label).strip("_") or f"material{group.material}"
        name = f"{stem}_ao_{slug}"
        if name in seen:
            name = f"{name}_{g}"
        seen.add(name)
        names.append(name)
    return names


def rebuild_primitive(doc: Document, prim: pygltflib.Primitive, layout: PartLayout) -> int:
    """Split ``prim``'s vertices as ``layout`` says, add its UVs as the next TEXCOORD set; returns that set."""
    rows = layout.vertex_map
    attrs = prim.attributes
    for name, index in list(vars(attrs).items()):
        if isinstance(index, int):
            setattr(attrs, name, doc.gather_accessor(index, rows, minmax=name == "POSITION"))
    for target in prim.targets or []:
        items = target.items() if isinstance(target, dict) else vars(target).items()
        for name, index in list(items):
            if isinstance(index, int):
                new = doc.gather_accessor(index, rows, minmax=name == "POSITION")
                if isinstance(target, dict):
                    target[name] = new
                else:
                    setattr(target, name, new)
    k = 0
    while getattr(attrs, f"TEXCOORD_{k}", None) is not None:
        k += 1
    setattr(attrs, f"TEXCOORD_{k}", doc.add_accessor(layout.uv.astype(np.float32)))
    index_type = np.uint16 if len(rows) < 65535 else np.uint32
    prim.indices = doc.add_accessor(layout.faces.astype(index_type).ravel(), target=ELEMENT_ARRAY_BUFFER)
    prim.mode = 4  # TRIANGLES (strips and fans were unrolled; written, as it reads back)
    return k


def _packed(doc: Document, texture: int, ao: np.ndarray) -> np.ndarray:
    """The metallicRoughness image with AO in R, as (H, W, 3) in [0, 1]."""
    pixels = read_texture_image(doc, texture)
    out = np.zeros(pixels.shape[:2] + (3,))
    c = pixels.shape[2]
    out[:, :, 1] = pixels[:, :, 1] if c >= 2 else pixels[:, :, 0]
    out[:, :, 2] = pixels[:, :, 2] if c >= 3 else pixels[:, :, 0]
    out[:, :, 0] = ao
    return out


def _earlier_texture(doc: Document, group, wrap: int) -> int | None:
    """The AO texture an earlier aobake bake wired into every material of ``group`` and into nothing else,
    sampled as this image will be (``wrap``), or None: a re-bake of its own output writes its image over
    that one, so the file keeps its layout and the same bake writes the same bytes (added beside it, each
    re-bake left the last AO image in the file: the truck grew by 49 kB a bake)."""
    gltf = doc.gltf
    if any(m is None or not 0 <= m < len(gltf.materials) for m in group.materials):
        return None
    infos = [gltf.materials[m].occlusionTexture for m in group.materials]
    if any(occlusion_mark(info) is None for info in infos) or len({info.index for info in infos}) != 1:
        return None
    texture = infos[0].index
    if not 0 <= texture < len(gltf.textures):
        return None
    wired = [m for m, material in enumerate(gltf.materials)
             if material.occlusionTexture is not None and material.occlusionTexture.index == texture]
    source = gltf.textures[texture].source
    sampler = gltf.textures[texture].sampler
    if set(wired) != set(group.materials) or source is None or sum(t.source == source for t in gltf.textures) > 1 \
            or sampler is None or not 0 <= sampler < len(gltf.samplers) \
            or (gltf.samplers[sampler].wrapS, gltf.samplers[sampler].wrapT) != (wrap, wrap):
        return None
    return texture


def _rewritten(doc: Document, texture: int | None, png: bytes, filename: str, is_glb: bool, output: Path,
               new_files) -> int | None:
    """``texture`` (``_earlier_texture``) with ``png`` written over its image, where it is the same image
    again (a glb's embedded image of the same length, a .gltf's file of the same name); else None."""
    if texture is None:
        return None
    image = doc.gltf.images[doc.gltf.textures[texture].source]
    if image.name != Path(filename).stem:
        return None
    if is_glb and image.uri is None and image.bufferView is not None and doc.rewrite_view(image.bufferView, png):
        return texture
    if not is_glb and image.uri == filename:
        new_files[output.parent / filename] = png
        return texture
    return None


def _add_image(doc: Document, png: bytes, filename: str, is_glb: bool, output: Path, new_files, sampler) -> int:
    """A new image + texture: embedded in a .glb, a file beside a .gltf; returns the texture index."""
    gltf = doc.gltf
    stem = Path(filename).stem
    if is_glb:
        image = pygltflib.Image(bufferView=doc.add_buffer_view(png), mimeType="image/png", name=stem)
    else:
        image = pygltflib.Image(uri=filename, name=stem)
        new_files[output.parent / filename] = png
    gltf.images.append(image)
    gltf.textures.append(pygltflib.Texture(source=len(gltf.images) - 1, sampler=sampler, name=stem))
    return len(gltf.textures) - 1
