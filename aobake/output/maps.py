"""Maps only: ``aobake bake model.fbx model_ao.png --texture 2048`` writes just the AO map(s), on the model's
own UVs, ready to import into an engine beside the model.

- One map (one material, or every material on one UV layout): the output's own name.  Several: one map per
  material, ``<stem>_<material>.png`` (the names a glTF bake gives its images, less the ``_ao``).
- The pixels are the very ones a glTF texture bake embeds (same encoder, same bits: tested byte for byte);
  ``.exr`` writes float32 EXR.
- A map is only of use on the UVs the model already has.  Where the model has none that can carry a bake
  (``--uv auto`` would generate a layout), the bake is refused unless ``--uv generate`` asks for it; then
  the map fits the new layout only, so that layout is written too, as ``<stem>_layout.glb`` (the model
  with the new UVs and the map wired in), and the report says so.
- A UDIM image (``sampling.udim``) is one file per tile, ``<name>.1001.png`` (``--udim-pattern mudbox``:
  ``<name>_u1_v1.png``), each at ``--texture`` size; its maps beside AO are tiled alike.
- Every file of the output is committed together: a failure leaves none of them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.core.errors import OutputError
from aobake.core.settings import BakeSettings
from aobake.io.files import Written, commit_files, external_files
from aobake.output.extramaps import encoded, standalone_files
from aobake.io.scene import Scene
from aobake.output.existing import multiplied, with_artist_maps
from aobake.output.pack import check_pack, packed_file
from aobake.output.texture import image_names, texture_files
from aobake.sampling.texels import AoImage
from aobake.sampling.udim import tile_name
from aobake.sampling.uv import UvPlan

MAP_SUFFIXES = (".png", ".exr")


def map_paths(output: Path, plan: UvPlan) -> list[Path]:
    """The file of each map group: ``output`` for one, else ``<stem>_<material>`` beside it."""
    output = Path(output)
    if len(plan.groups) == 1:
        return [output]
    prefix = f"{output.stem}_ao_"
    return [output.with_name(f"{output.stem}_{name[len(prefix):]}{output.suffix}")
            for name in image_names(output, plan)]


def tile_files(path: Path, image: AoImage, values: np.ndarray, settings: BakeSettings) -> dict[Path, bytes]:
    """{file: bytes} of ``values`` laid out as ``image`` is: ``path``, or one file per UDIM tile."""
    return {path if udim is None else path.with_name(tile_name(path.stem, udim, settings.udim_pattern) + path.suffix):
            encoded(tile, path.suffix, settings.bit_depth) for udim, tile in image.tile_images(values)}


def check_plan(scene: Scene, plan: UvPlan, settings: BakeSettings, output: Path) -> None:
    """Refuse, right after the UV stage (before the bake's cost), what the write stage could not do: maps alone
    (an image ``output``) that fit no UVs of the model, a ``--pack-into`` the plan can't fill, and a material
    over several UDIM tiles in a glTF (which has no UDIM)."""
    maps_only = Path(output).suffix.lower() in MAP_SUFFIXES
    if settings.pack_into is not None and any(g.tiles for g in plan.groups):
        raise OutputError(f"{output}: --pack-into packs AO into one image, and the bake's UVs are UDIM tiles: "
                          f"bake the tiles as maps alone, or drop --pack-into")
    if settings.pack_into is not None:
        check_pack(plan, settings, output, maps_only)
    if maps_only:
        check_layout(scene, plan, settings, output)
    tiled = [g for g in plan.groups if len(g.tiles) > 1]
    if tiled and Path(output).suffix.lower() in (".glb", ".gltf"):
        group = tiled[0]
        raise OutputError(f"{scene.source}: {group.name}'s UVs are UDIM tiles {', '.join(map(str, group.tiles))}, "
                          f"and glTF has no UDIM (a material reads one image): bake its tiles as maps alone "
                          f"({Path(output).stem}_ao.png writes {tile_name(Path(output).stem + '_ao', group.tiles[0], settings.udim_pattern)}.png, ...) "
                          f"or into a USD layer (.usda, wired as <UDIM>), or --uv generate for one new layout")


def check_layout(scene: Scene, plan: UvPlan, settings: BakeSettings, output: Path) -> None:
    """Refuse (``OutputError``) maps alone that would fit no UVs of the model: a generated layout that
    ``--uv generate`` did not ask for; and ``--pack-orm``, which has no glTF image to pack into."""
    if settings.pack_orm:
        raise OutputError(f"{output}: --pack-orm packs AO into the glTF's metallicRoughness image, and a map "
                          f"output has none: bake to a .glb, or drop --pack-orm")
    if settings.image_format != Path(output).suffix.lower()[1:] and settings.image_format != "png":
        raise OutputError(f"{output}: --format {settings.image_format} and a {Path(output).suffix} output disagree: "
                          f"name the output {Path(output).stem}.{settings.image_format}, or drop --format")
    generated = [g for g in plan.groups if g.generated_now]
    if generated and settings.uv != "generate":
        raise OutputError(f"{scene.source}: has no UV set that can carry a bake ({'; '.join(generated[0].reasons)}):"
                          f" a map alone would fit no UVs of the model; add --uv generate (the map then fits a new "
                          f"layout, written beside it as {Path(output).stem}_layout.glb), or bake to a .glb")


def write_maps(scene: Scene, plan: UvPlan, images: tuple[AoImage, ...], output: Path, settings: BakeSettings,
               normals: np.ndarray | None = None, maps: dict | None = None, distance: float = 1.0) -> Written:
    """Write the AO ``images`` as image files at ``output`` (and, for a generated layout, the layout), and the
    ``maps`` beside AO ({name: one per group}) beside each (``output.extramaps``)."""
    output = Path(output)  # (``check_plan`` refused, after the UV stage, what this could not write)
    products = multiplied(scene, plan, images, settings)
    artist = with_artist_maps(images, products)
    generated = [g.name for g in plan.groups if g.generated_now]
    files: dict[Path, bytes] = {}
    protected = [scene.source] + external_files(scene.document, scene.source)
    if settings.pack_into is not None:  # the packed copy is the output
        files = packed_file(plan, artist, output, settings, maps_only=True)
        changes = [f"{plan.groups[0].name}: AO written into {settings.channel.upper()} of a copy of "
                   f"{Path(settings.pack_into).name}, {output.name} (its other channels kept)"]
        said = tuple(line for p in products if p is not None for line in p.warnings)
        return commit_files(files, tuple(changes), said, protected + [Path(settings.pack_into)])
    paths = map_paths(output, plan)
    changes = []
    for g, (image, path) in enumerate(zip(artist, paths)):
        tiles = tile_files(path, image, image.values, settings)
        files.update(tiles)
        group = plan.groups[g]
        changes.append(f"{group.name}: {group.width // max(len(group.tiles), 1)}x{group.height} AO map " +
                       (f"{path.name}" if not group.tiles else
                        f"tiles {', '.join(p.name for p in tiles)}") + " on " +
                       (f"TEXCOORD_{group.texcoord}" if group.texcoord is not None else "a generated layout"))
    extra = standalone_files(paths, maps or {}, settings, artist)
    files.update(extra)
    changes += [f"{p.name} beside it" for p in extra]
    warnings: list[str] = []
    if not generated:  # (the layout's writer says them with its own changes)
        changes += [note for p in products if p is not None for note in p.notes]
        warnings += [line for p in products if p is not None for line in p.warnings]
    if generated:
        layout = output.with_name(f"{output.stem}_layout.glb")
        more, layout_changes, layout_warnings, _ = texture_files(scene, plan, images, layout, settings, normals,
                                                                 products, maps, distance)
        files.update(more)
        changes += list(layout_changes) + [f"the map fits a new layout only: written as {layout.name} (the model "
                                           f"with the new UVs, the map wired in)"]
        warnings += list(layout_warnings)
    return commit_files(files, tuple(changes), tuple(warnings), protected)
