"""The options of ``aobake bake`` (every setting's flag, and the batch and output flags), and the rules on
which of them contradict each other (``flag_conflict``): the command itself is ``tools.cli``'s."""

from __future__ import annotations

from pathlib import Path

import click

from aobake.core import registry
from aobake.core.checks import NORMAL_FORMATS, THICKNESS_METHODS
from aobake.core.settings import (BATCH_OUTPUT_TYPES, BIT_DEPTHS, CHANNELS, COMPRESSIONS, DEFAULTS, ENCODINGS,
                                  EXISTING_COLOR, EXISTING_OCCLUSION, HIDDEN_NOTE, IMAGE_FORMATS, INTEGERS, INVERTED,
                                  METHODS, OCCLUDERS, OCCLUSION, PRESET_EVALUATES, PRESETS, PROBE_COUNTS,
                                  PROJECTIONS, RANGES, TWO_SIDED, UDIM_PATTERNS, UP_CHOICES, UV_MODES, VERTEX_FITS)


def setting_range(name):
    low, high = RANGES[name]
    return click.IntRange(int(low), int(high)) if name in INTEGERS else click.FloatRange(low, high)


OPTIONS = [
    click.option("-o", "--output", "output_option", type=click.Path(path_type=Path), default=None,
                  help="Output file, or the output folder of a folder batch (the same as OUTPUT)."),
    click.option("--radius", type=setting_range("radius"), default=None,
                  help="AO radius in world units (distance of the last tap). [default: --radius-fraction of the "
                       "bbox diagonal]"),
    click.option("--radius-fraction", type=setting_range("radius_fraction"), default=DEFAULTS.radius_fraction,
                  show_default=True, help="AO radius as a fraction of the scene's bounding-box diagonal."),
    click.option("--taps", type=setting_range("taps"), default=DEFAULTS.taps, show_default=True,
                  help="Samples along the normal (5 = the original calcAO)."),
    click.option("--falloff", type=setting_range("falloff"), default=DEFAULTS.falloff, show_default=True,
                  help="Weight factor from one tap to the next."),
    click.option("--strength", type=setting_range("strength"), default=DEFAULTS.strength, show_default=True,
                  help="ao = clamp(1 - strength * occlusion)."),
    click.option("--sky/--no-sky", default=DEFAULTS.sky, show_default=True,
                  help="Multiply by the sky term 0.5 + 0.5 n.up (a lighting choice, off for plain AO)."),
    click.option("--up", type=click.Choice(UP_CHOICES), default=DEFAULTS.up, show_default=True,
                  help="Up axis of the sky term (+y is glTF's; many OBJ/STL files are +z)."),
    click.option("--quality", type=click.Choice(tuple(PRESETS)), default=None,
                  help="A preset from the accuracy study (docs/quality.md); explicit flags override it. "
                       + "; ".join(f"{name}: {what}" for name, what in PRESET_EVALUATES.items()) + ". " + HIDDEN_NOTE),
    click.option("--method", type=click.Choice(METHODS), default=DEFAULTS.method, show_default=True,
                  help="auto: the grid, or the exact SDF at the taps where they are fewer than the grid's nodes "
                       "(small vertex bakes); grid: sparse trilinear SDF grid; exact: exact mesh SDF at every tap "
                       "(reference for the grid); raytrace: ray-traced AO with Embree (reference for calcAO); "
                       "cones: cones traced through the SDF, close to ray-traced AO without its noise."),
    click.option("--rays", type=setting_range("rays"), default=DEFAULTS.rays, show_default=True,
                  help="Rays per sample with --method raytrace."),
    click.option("--cones", type=setting_range("cones"), default=DEFAULTS.cones, show_default=True,
                  help="Cones per sample with --method cones."),
    click.option("--cone-steps", type=setting_range("cone_steps"), default=DEFAULTS.cone_steps, show_default=True,
                  help="Field reads along each cone with --method cones."),
    click.option("--fit-rays", type=setting_range("fit_rays"), default=DEFAULTS.fit_rays, show_default=True,
                  help="With --method cones: fit its AO per scene to ray tracing at this many rays on 2,048 samples "
                       "(monotone, checked on held-out samples); 0: the cones alone. --quality best: 256."),
    click.option("--hidden-rays", type=setting_range("hidden_rays"), default=None,
                  help="Rays for each sample the field can't see (inside another solid, under a layer nearer than "
                       "the first tap), with --method auto, grid, exact or cones; 0: the field's own answer there. "
                       "[default: 16 per texel, 64 per vertex; --quality best: 64]"),
    click.option("--probes", type=click.Choice([str(p) for p in PROBE_COUNTS]), default=str(DEFAULTS.probes),
                  show_default=True, help="calcAO probes per sample: 1 along the normal, 5 or 9 spread over the "
                                          "hemisphere."),
    click.option("--cell-ratio", type=setting_range("cell_ratio"), default=DEFAULTS.cell_ratio, show_default=True,
                  help="Grid cell size as a fraction of the radius (smaller: more accurate, slower)."),
    click.option("--vertex-fit", type=click.Choice(VERTEX_FITS), default=DEFAULTS.vertex_fit, show_default=True,
                  help="Vertex bakes: point = the AO at each vertex; least-squares = the values whose interpolation "
                       "over each triangle is nearest its AO (read at points over the triangles); auto = least squares "
                       "on parts whose triangles are large against the radius, points on dense meshes."),
    click.option("--encoding", type=click.Choice(ENCODINGS), default=DEFAULTS.encoding, show_default=True,
                  help="Vertex AO in glTF: color (COLOR_0), uv (TEXCOORD_n + grey-ramp occlusionTexture), "
                       "attribute (_OCCLUSION)."),
    click.option("--existing-color", type=click.Choice(EXISTING_COLOR), default=DEFAULTS.existing_color,
                  show_default=True, help="With --encoding color, what to do with an existing COLOR_0 "
                                          "(the original is kept as the next COLOR_n)."),
    click.option("--texture", type=setting_range("texture"), default=None, metavar="SIZE",
                  help="Bake AO textures of SIZE x SIZE texels (one per material) instead of vertex AO."),
    click.option("--uv", type=click.Choice(UV_MODES + tuple(str(k) for k in range(8))), default=DEFAULTS.uv,
                  show_default=True, help="Texture layout: auto (the first existing UV set that can carry a bake, "
                                          "else generated), existing (TEXCOORD_0 as it is), generate (xatlas), or a "
                                          "set index."),
    click.option("--format", "image_format", type=click.Choice(IMAGE_FORMATS), default=DEFAULTS.image_format,
                  show_default=True, help="Texture file format; exr also writes a 16-bit PNG the glTF refers to."),
    click.option("--bit-depth", type=click.Choice([str(b) for b in BIT_DEPTHS]), default=str(DEFAULTS.bit_depth),
                  show_default=True, help="PNG bits per channel."),
    click.option("--supersample", type=setting_range("supersample"), default=DEFAULTS.supersample, show_default=True,
                  help="Average N x N samples per texel."),
    click.option("--padding", type=setting_range("padding"), default=None,
                  help="Texels of dilation around charts (and gap between generated charts). "
                       "[default: max(2, SIZE / 128)]"),
    click.option("--existing-occlusion", type=click.Choice(EXISTING_OCCLUSION), default=DEFAULTS.existing_occlusion,
                  show_default=True, help="A material that already has an occlusion map: multiply it by the baked AO, "
                                          "replace it, keep it (that material is not baked), or stop with an error."),
    click.option("--udim-pattern", type=click.Choice(UDIM_PATTERNS), default=DEFAULTS.udim_pattern, show_default=True,
                  help="A UDIM bake's tile files (UVs in tiles 1001, 1002, ...): mari (name.1001.png) or mudbox "
                       "(name_u1_v1.png)."),
    click.option("--compress", type=click.Choice(COMPRESSIONS), default=DEFAULTS.compress, show_default=True,
                  help="A glTF output's geometry: auto (as the input's: a Draco input gives a Draco output), none, "
                       "draco or meshopt."),
    click.option("--pack-orm", is_flag=True, default=DEFAULTS.pack_orm,
                  help="Write AO into R of the material's metallicRoughness image (same UV set), keeping G and B."),
    click.option("--pack-into", type=click.Path(dir_okay=False), default=None, metavar="IMAGE",
                  help="Also write AO into --channel of a copy of IMAGE (a packed map of the model's UVs: Unreal ORM "
                       "R, Unity HDRP mask map G), keeping its other channels; with an image OUTPUT, that copy is it."),
    click.option("--channel", type=click.Choice(CHANNELS), default=DEFAULTS.channel, show_default=True,
                  help="The channel of --pack-into that takes the AO."),
    click.option("--include-unlit", is_flag=True, default=DEFAULTS.include_unlit,
                  help="Bake maps for unlit (KHR_materials_unlit) materials too."),
    click.option("--blend-occludes", is_flag=True, default=DEFAULTS.blend_occludes,
                  help="Alpha-blended primitives (glass, decals) cast occlusion too (by default they only receive it)."),
    click.option("--inverted", type=click.Choice(INVERTED), default=DEFAULTS.inverted, show_default=True,
                  help="A closed shell wound inside-out around other geometry (a room, a sky box): room = empty "
                       "inside; solid = solid, as its winding says."),
    click.option("--two-sided", type=click.Choice(TWO_SIDED), default=DEFAULTS.two_sided, show_default=True,
                  help="Open sheets (cards, leaves, panes) get the mean AO of both sides: auto = those whose glTF "
                       "material is doubleSided; on = every sheet; off = along the normal only."),
    click.option("--device", type=click.Choice(("auto",) + tuple(registry.BACKENDS)), default=DEFAULTS.device,
                  show_default=True, help="Where the field is built and the estimator runs: auto = an NVIDIA GPU where "
                                          "CuPy (aobake[cuda]) finds one, else the CPU."),
    click.option("--high", multiple=True, type=click.Path(path_type=Path), metavar="HIGH",
                  help="Bake the AO of this high-poly source onto INPUT (a file, a folder of parts, or repeated: "
                       "several files). Parts pair by name (body_low / body_high)."),
    click.option("--cage", type=click.Path(path_type=Path), default=None,
                  help="High-to-low: project from this cage (INPUT's topology, pushed out) instead of along the normals."),
    click.option("--ray-front", type=click.FloatRange(0, None), default=None,
                  help="High-to-low: how far projection rays reach out along the normal, world units. "
                       "[default: 5% of INPUT's bounding-box diagonal]"),
    click.option("--ray-back", type=click.FloatRange(0, None), default=None,
                  help="High-to-low: how far they reach behind the surface. [default: as --ray-front's]"),
    click.option("--projection", type=click.Choice(PROJECTIONS), default=DEFAULTS.projection, show_default=True,
                  help="High-to-low without a cage: the nearer hit of a ray each way along the normal, or the first "
                       "hit of one ray from --ray-front out, inward (as a cage's: Blender, Substance, Marmoset)."),
    click.option("--occluders", type=click.Choice(OCCLUDERS), default=DEFAULTS.occluders, show_default=True,
                  help="High-to-low: what casts occlusion."),
    click.option("--occlusion", type=click.Choice(OCCLUSION), default=DEFAULTS.occlusion, show_default=True,
                  help="High-to-low: from the whole scene, or each bake group from its own parts (exploded assets)."),
    click.option("--low-suffix", default=DEFAULTS.low_suffix, show_default=True,
                  help="High-to-low: the name ending of low-poly parts, for pairing."),
    click.option("--high-suffix", default=DEFAULTS.high_suffix, show_default=True,
                  help="High-to-low: the name ending of high-poly parts, for pairing."),
    click.option("--miss-map", type=click.Path(path_type=Path), default=None, metavar="PNG",
                  help="High-to-low texture bakes: write where the projection hit (grey), fell back (yellow) or "
                       "missed (red)."),
    click.option("--maps", default="ao", show_default=True, metavar="ao[,bent-normal][,thickness]",
                  help="What to bake: AO, and beside it bent normals and thickness (each computed only when named; "
                       "see docs/maps.md)."),
    click.option("--normal-format", type=click.Choice(NORMAL_FORMATS), default=DEFAULTS.normal_format,
                  show_default=True, help="A bent normal map's space: tangent space with +Y green (opengl, glTF's), "
                                          "green flipped (directx), or the scene's own axes (object)."),
    click.option("--thickness-distance", type=click.FloatRange(0, None, min_open=True), default=None, metavar="DIST",
                  help="How far thickness reaches into the inside, world units; the map's white. [default: the AO radius]"),
    click.option("--thickness-method", type=click.Choice(THICKNESS_METHODS), default=DEFAULTS.thickness_method,
                  show_default=True, help="Thickness from the distance field (field) or ray traced (rays, the "
                                          "reference); auto = the field with calcAO and the cones on one closed "
                                          "solid, rays on open meshes, sheets, several parts and with --method "
                                          "raytrace."),
    click.option("--floor", default=str(DEFAULTS.floor), show_default=True, metavar="off|auto|HEIGHT",
                  help="A floor plane that occludes (a prop's contact shadow): auto = under the lowest point, along --up."),
    click.option("--usd-variant", "usd_variants", multiple=True, metavar="SET=NAME",
                  help="USD input: select NAME in the variant set SET on every prim that has that set (repeatable; "
                       "made in the stage's session layer: the files are not touched)."),
    click.option("--usd-flatten", is_flag=True, default=DEFAULTS.usd_flatten,
                  help="USD output: the composed stage flattened into the output layer, instead of a layer that "
                       "sublayers the input."),
    click.option("--usd-display-color", is_flag=True, default=DEFAULTS.usd_display_color,
                  help="USD vertex bakes: also multiply the AO into primvars:displayColor (primvars:ao always)."),
    click.option("--config", type=click.Path(path_type=Path), default=None,
                  help="TOML file of settings (keys are the setting names, e.g. radius_fraction = 0.05); "
                       "flags override it."),
    click.option("--report", type=click.Path(path_type=Path), default=None,
                  help="Write a JSON report (settings, counts, timings, AO min/mean/max, warnings)."),
    click.option("--include", multiple=True, metavar="GLOB",
                  help="Batch: bake only files matching GLOB (repeatable; '*.glb' matches at any depth, 'a/**' "
                       "under a/)."),
    click.option("--exclude", multiple=True, metavar="GLOB", help="Batch: skip files matching GLOB (repeatable)."),
    click.option("-j", "--jobs", type=click.IntRange(1, 256), default=None,
                  help="Batch: worker processes. [default: the cores]"),
    click.option("--force", is_flag=True, help="Batch: rebake files the manifest says are unchanged."),
    click.option("--fail-fast", is_flag=True, help="Batch: stop at the first failed file."),
    click.option("--scheduler", metavar="ADDRESS", default=None,
                  help="Batch: run the files as tasks on this Dask scheduler (tcp://host:8786; needs aobake[cluster])."),
    click.option("--out-type", type=click.Choice(BATCH_OUTPUT_TYPES), default="glb", show_default=True,
                  help="Batch: the output file type of each baked file."),
    click.option("--preview", "preview_png", type=click.Path(path_type=Path), default=None, metavar="PNG",
                  help="After the bake, render the output's preview contact sheet (see 'aobake preview')."),
    click.option("-v", "--verbose", is_flag=True, help="Show per-stage timings."),
    click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors."),
]


def bake_options(command):
    """``command`` with every option of ``OPTIONS``, in their order in ``--help``."""
    for option in reversed(OPTIONS):
        command = option(command)
    return command


TEXTURE_ONLY = ("uv", "image_format", "bit_depth", "supersample", "padding", "pack_orm", "pack_into", "channel",
                "include_unlit", "existing_occlusion", "udim_pattern")
VERTEX_ONLY = ("encoding", "existing_color", "vertex_fit")


def flag_conflict(explicit: set[str], flags: dict, quality: str | None = None) -> str | None:
    """The first pair of command-line flags that contradict each other, in words naming both (``quality``:
    the preset they apply over)."""
    def name(field):
        return "--" + {"image_format": "format"}.get(field, field).replace("_", "-")

    if {"radius", "radius_fraction"} <= explicit:
        return "--radius and --radius-fraction can not be used together: pick one"
    texture = flags.get("texture") is not None
    for field in TEXTURE_ONLY:
        if field in explicit and not texture:
            return f"{name(field)} applies to texture bakes: add --texture SIZE, or drop {name(field)}"
    for field in VERTEX_ONLY:
        if field in explicit and texture:
            return f"{name(field)} applies to vertex bakes, and --texture makes a texture bake: drop one of them"
    if "method" not in explicit and quality:  # the preset's method (--quality best: cones)
        flags = dict(flags, method=PRESETS[quality].get("method", flags.get("method")))
    if "rays" in explicit and flags.get("method") != "raytrace":
        return "--rays applies to --method raytrace: add it, or drop --rays"
    if "hidden_rays" in explicit and flags.get("method") == "raytrace":
        return "--hidden-rays is for the estimators that read a field; --method raytrace traces every sample"
    if "probes" in explicit and flags.get("method") in ("raytrace", "cones"):
        return f"--probes is calcAO's, and --method {flags['method']} is another estimator: drop one of them"
    bent = "bent-normal" in str(flags.get("maps", ""))  # (with calcAO the cones make the bent normals)
    for field in ("cones", "cone_steps", "fit_rays"):
        if field in explicit and flags.get("method") != "cones" and not (bent and field != "fit_rays"):
            return f"{name(field)} applies to --method cones: add it, or drop {name(field)}"
    if "channel" in explicit and flags.get("pack_into") is None:
        return "--channel names the channel of --pack-into IMAGE: add it, or drop --channel"
    return None
