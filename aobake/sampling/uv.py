"""Stage 2a of a texture bake, uv: which UV layout each AO image uses, checked or generated.

Images: a material whose own UVs can carry the bake gets its own AO image on
those UVs (they span the unit square independently of other materials).
Every primitive that needs a generated layout goes into one shared atlas for
the scene, as engines treat lightmaps: one texture, uniform texel density
across materials, and no texture space wasted on small parts (a 2048^2 image
per material would spend most of its texels on a truck's window trim).
Each of those materials' occlusionTexture names the atlas.

``--uv auto`` takes, per material, the first existing TEXCOORD set that can
carry a bake on all of that material's primitives, else generates one with
xatlas.  A set can carry a bake when, at the check resolution:

- every coordinate is finite;
- UVs are read modulo the unit tile, as the repeating sampler the AO texture
  gets reads them: a triangle in another tile is moved into [0, 1], and one
  that crosses a tile border is baked in pieces where the sampler reads each
  part.  A triangle wider than one tile (a tiling floor) can't be held;
- at most ``COLLAPSED_TOLERANCE`` of the surface area sits on UV triangles of
  zero area (palette-style UVs), which no texel can hold;
- at most ``OVERLAP_TOLERANCE`` of covered texels are claimed by two or more
  triangles (overlapping or mirrored-onto-each-other shells).  Instances of
  one mesh are not counted as overlap: they share its texels (see below).

KHR_texture_transform changes how a material's own textures read their UVs,
not the raw TEXCOORD values an occlusion map without a transform reads, so the
check (and the bake) uses the raw values.

A mesh used by several nodes keeps one layout; its texels hold the mean AO
of its instances (a vertex bake gives each instance its own AO).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core.errors import SettingsError
from aobake.io.marks import artist_occlusion
from aobake.io.scene import Scene
from aobake.sampling.atlas import generate_layout, holding
from aobake.sampling.layout import PartLayout, TILE_SLACK, source_faces, source_key, wrap_into_tile
from aobake.sampling.raster import coverage_counts
from aobake.sampling.udim import is_udim, strip_uv, triangle_tiles
from aobake.core.settings import BakeSettings

OVERLAP_TOLERANCE = 0.02    # share of covered texels hit by two or more triangles
COLLAPSED_TOLERANCE = 0.02  # share of surface area on zero-area UV triangles
CHECK_RESOLUTION = 1024     # texels per side for the overlap check (at most)


@dataclass(frozen=True)
class MapGroup:
    """One AO image and the primitives baked into it.

    name:      a readable label ("material 0 'truck'", "generated atlas").
    materials: glTF material indices (None: no material) of its primitives.
    parts:     indices into ``Scene.parts`` (every instance).
    texcoord:  the existing TEXCOORD set used, or None for the generated atlas.
    reasons:   per material, why this layout, in words.
    width, height: texels (a UDIM image: its tiles side by side, ``height`` square each).
    pack_orm:  AO goes into R of the (one) material's metallicRoughness image.
    tiles:     the UDIM tiles the image's UVs occupy, in the strip's order (``sampling.udim``); () for a
               layout in the unit tile (or wrapped into it).
    """

    name: str
    materials: tuple[int | None, ...]
    parts: tuple[int, ...]
    texcoord: int | None
    reasons: tuple[str, ...]
    width: int
    height: int
    pack_orm: bool = False
    tiles: tuple[int, ...] = ()

    @property
    def material(self) -> int | None:
        """The material of a one-material image (existing UVs)."""
        return self.materials[0]

    def describe(self) -> dict:
        uv = f"TEXCOORD_{self.texcoord}" if self.texcoord is not None else "generated (xatlas)"
        size = [self.width // max(len(self.tiles), 1), self.height]
        return {"image": self.name, "uv": uv, "size": size, "pack_orm": self.pack_orm, "tiles": list(self.tiles),
                "parts": len(self.parts), "materials": [
                    {"material": m, "reason": r} for m, r in zip(self.materials, self.reasons)]}


@dataclass(frozen=True)
class UvPlan:
    """Every AO image to bake, and the layout of each baked part (None: not baked)."""

    groups: tuple[MapGroup, ...]
    layouts: tuple[PartLayout | None, ...]
    notes: tuple[str, ...] = ()


def plan_uvs(scene: Scene, settings: BakeSettings, generate: bool = True) -> UvPlan:
    """Choose (and with ``generate``, build) the UV layout of every AO image for ``settings``."""
    size = settings.texture or CHECK_RESOLUTION
    notes: list[str] = []
    groups: list[MapGroup] = []
    layouts: list[PartLayout | None] = [None] * len(scene.parts)
    atlas_materials, atlas_parts, atlas_reasons = [], [], []
    for material, members in _material_groups(scene).items():
        label = _material_label(scene, material)
        if any(scene.parts[i].unlit for i in members) and not settings.include_unlit:
            notes.append(f"{label}: unlit (KHR_materials_unlit) ignores occlusion: no AO map "
                         f"(--include-unlit bakes one anyway)")
            continue
        if existing_occlusion(scene, material) is not None:
            if settings.existing_occlusion == "error":
                raise SettingsError(f"{scene.source}: {label} already has an occlusion map; --existing-occlusion "
                                    f"multiply, replace or keep says what to do with it")
            if settings.existing_occlusion == "keep":
                notes.append(f"{label}: keeps its own occlusion map (--existing-occlusion keep): not baked")
                continue
        width, height, orm_set, pack_note = _image_size(scene, material, size, settings)
        k, reason, found, tiles = _choose_set(scene, members, settings, min(width, height))
        pack = orm_set is not None and k == orm_set
        if orm_set is not None and not pack:
            notes.append(f"{label}: --pack-orm needs the metallicRoughness texture's TEXCOORD_{orm_set}, but the "
                         f"bake uses {'a new layout' if k is None else f'TEXCOORD_{k}'}: AO goes into its own image")
            width = height = size
        elif pack_note:
            notes.append(f"{label}: {pack_note}")
        if k is None:
            atlas_materials.append(material)
            atlas_parts.extend(members)
            atlas_reasons.append(reason)
            continue
        if tiles and pack:
            notes.append(f"{label}: --pack-orm: its UVs are UDIM tiles {', '.join(map(str, tiles))}, and the "
                         f"metallicRoughness image one image: AO goes into its own tiles")
            pack, width, height = False, size, size
        groups.append(MapGroup(label, (material,), tuple(members), k, (reason,), width * max(len(tiles), 1), height,
                               pack, tiles))
        for i in members:
            layouts[i] = found[source_key(scene.parts[i])]
    if atlas_parts:
        groups.append(MapGroup("generated atlas", tuple(atlas_materials), tuple(atlas_parts), None,
                               tuple(atlas_reasons), size, size))
        if generate:
            made = generate_layout(scene, atlas_parts, size, settings.texture_padding)
            if not made.fits:
                notes.append(f"generated atlas: its charts can't be {settings.texture_padding} texels apart in "
                             f"{size}^2 (their padding alone overflows it); scaled to fit, they are "
                             f"{made.gap:.2f} apart (a {holding(made.side)}^2 map with --padding "
                             f"{settings.texture_padding} holds them)")
            for i in atlas_parts:
                layouts[i] = made.layouts[source_key(scene.parts[i])]
    return UvPlan(tuple(groups), tuple(layouts), tuple(notes))


def _choose_set(scene: Scene, members, settings: BakeSettings, size: int):
    """(set index or None, reason, {source key: PartLayout}, UDIM tiles) for one material's primitives."""
    mode = settings.uv
    sets = min(scene.parts[i].texcoords for i in members)
    if mode == "generate":
        return None, "--uv generate", {}, ()
    if mode == "auto":
        if sets == 0:
            return None, "no UV set on every primitive: generated", {}, ()
        problems = []
        for k in range(sets):
            found, problem, tiles = check_uv_set(scene, members, k, size)
            if problem is None:
                udim = f" (UDIM tiles {', '.join(map(str, tiles))})" if tiles else ""
                return k, f"TEXCOORD_{k} can carry a bake{udim}", found, tiles
            problems.append(f"TEXCOORD_{k}: {problem}")
        return None, "; ".join(problems) + ": generated", {}, ()
    k = 0 if mode == "existing" else int(mode)
    if k >= sets:
        raise SettingsError(f"{scene.source}: --uv {mode}: not every primitive of "
                            f"{_material_label(scene, scene.parts[members[0]].material)} has TEXCOORD_{k}")
    found, problem, tiles = check_uv_set(scene, members, k, size)
    return k, f"--uv {mode}" + (f" (used as it is, although {problem})" if problem else ""), found, tiles


def check_uv_set(scene: Scene, members, k: int, size: int):
    """({source key: PartLayout}, problem or None, UDIM tiles or ()): can TEXCOORD_k of these parts carry a
    bake?  A UDIM set (``sampling.udim``) is laid out as the strip of its tiles, and checked there."""
    found: dict = {}
    areas, uv_areas, crossing, broken, raw = [], [], 0, 0, {}
    for i in members:
        part = scene.parts[i]
        key = source_key(part)
        if key in found:
            continue  # instances share one layout
        uv = scene.part_texcoords(part, k)
        faces = source_faces(scene, part)
        tri = uv[faces]
        bad = ~np.isfinite(tri).all(axis=(1, 2))
        broken += int(bad.sum())
        tri = np.where(bad[:, None, None], 0.0, tri)  # such triangles get no texels (zero UV area)
        wide = int((np.ptp(tri, axis=1) > 1 + TILE_SLACK).any(axis=1).sum())
        crossing += wide
        tri_uv, tri_face = wrap_into_tile(tri)
        found[key] = PartLayout(uv, faces, np.arange(len(uv)), tri_uv, tri_face)
        raw[key] = tri
        world = scene.vertices[part.vertex_offset + faces]
        areas.append(np.linalg.norm(np.cross(world[:, 1] - world[:, 0], world[:, 2] - world[:, 0]), axis=1))
        e0, e1 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        uv_areas.append(np.abs(e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]))
    if broken:
        return found, f"{broken} triangle(s) have NaN or infinite UVs", ()
    if crossing:
        return found, f"{crossing} triangle(s) span more than one UV tile (tiling UVs)", ()
    tiles = _udim_layouts(found, raw)
    area, uv_area = np.concatenate(areas), np.concatenate(uv_areas)
    collapsed = area[uv_area * size * size < 1e-6].sum() / max(area.sum(), 1e-300)
    if collapsed > COLLAPSED_TOLERANCE:
        return found, f"{100 * collapsed:.0f}% of the surface has zero UV area (collapsed or palette UVs)", ()
    if tiles:  # (checked at most 4096^2 texels over all tiles: 100 tiles at 4096^2 would be 1.6G counts)
        size = min(size, max(64, int(4096 / np.sqrt(len(tiles)))))
    width = size * max(len(tiles), 1)
    counts = coverage_counts(np.concatenate([f.tri_uv for f in found.values()]) * (width, size), width, size)
    covered = int((counts > 0).sum())
    if covered == 0:
        return found, "covers no texel", ()
    overlap = (counts > 1).sum() / covered
    if overlap > OVERLAP_TOLERANCE:
        return found, f"{100 * overlap:.0f}% of covered texels overlap (overlapping or mirrored shells)", ()
    return found, None, tiles


def _udim_layouts(found: dict, raw: dict) -> tuple[int, ...]:
    """The UDIM tiles of the parts' raw triangle UVs ``raw`` ({key: (F, 3, 2)}), their layouts in ``found``
    replaced by the strip's (``udim.strip_uv``); () where the set is not UDIM (``found`` unchanged)."""
    per_part = {key: triangle_tiles(tri) for key, tri in raw.items()}
    if any(t is None for t in per_part.values()) or not any(is_udim(t) for t in per_part.values()):
        return ()
    order = tuple(int(t) for t in np.unique(np.concatenate(list(per_part.values()))))
    for key, tri in raw.items():
        layout = found[key]
        found[key] = PartLayout(layout.uv, layout.faces, layout.vertex_map, strip_uv(tri, per_part[key], order),
                                np.arange(len(tri)))
    return order


def _material_groups(scene: Scene) -> dict:
    groups: dict = {}
    for i, part in enumerate(scene.parts):
        if part.face_count:
            groups.setdefault(part.material, []).append(i)
    return groups


def _material_label(scene: Scene, material: int | None) -> str:
    if material is None:
        return "no material"
    name = scene.document.gltf.materials[material].name if scene.document else None
    return f"material {material}" + (f" {name!r}" if name else "")


def _image_size(scene: Scene, material, size: int, settings: BakeSettings):
    """(width, height, ORM UV set or None, note): with --pack-orm, the metallicRoughness image's size."""
    if not settings.pack_orm:
        return size, size, None, None
    if material is None or scene.document is None:
        return size, size, None, "--pack-orm: no material with a metallicRoughness texture: own AO image"
    from aobake.io.image import read_texture_image

    pbr = scene.document.gltf.materials[material].pbrMetallicRoughness
    info = pbr.metallicRoughnessTexture if pbr is not None else None
    if info is None:
        return size, size, None, "--pack-orm: no metallicRoughness texture: AO goes into its own image"
    if info.extensions and "KHR_texture_transform" in info.extensions:
        return size, size, None, "--pack-orm: the metallicRoughness texture has a KHR_texture_transform: " \
                                  "AO goes into its own image"
    pixels = read_texture_image(scene.document, info.index)
    if pixels is None:
        return size, size, None, "--pack-orm: the metallicRoughness image can't be read: own AO image"
    height, width = pixels.shape[:2]
    note = None if (width, height) == (size, size) else \
        f"--pack-orm: baked at the metallicRoughness image's {width}x{height}, not {size}x{size}"
    return width, height, info.texCoord or 0, note


def existing_occlusion(scene: Scene, material: int | None):
    """The artist's occlusionTexture of the material (an ``OcclusionTextureInfo``), or None: aobake's own AO
    from an earlier bake is none (a re-bake replaces it), and where that bake multiplied into an artist's
    map, the artist's map is (``io.marks``)."""
    if material is None or scene.document is None:
        return None
    return artist_occlusion(scene.document, scene.document.gltf.materials[material].occlusionTexture)
