"""The ``aobake`` command line (click).  Defaults come from ``aobake.settings.DEFAULTS``.

Exit codes: 0 ok, 1 bake failed, 2 usage or bad settings, 3 unreadable or invalid input.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from pathlib import Path

import click
from click.core import ParameterSource

from aobake.core import registry
from aobake.core.version import __version__
from aobake.core.checks import NORMAL_FORMATS, THICKNESS_METHODS
from aobake.core.errors import EXIT_FAILED, AobakeError, OutputError
from aobake.core.settings import (BATCH_OUTPUT_TYPES, BIT_DEPTHS, DEFAULTS, ENCODINGS, EXISTING_COLOR,
                       EXISTING_OCCLUSION, IMAGE_FORMATS, INTEGERS,
                       CHANNELS, HIDDEN_NOTE, INVERTED, METHODS, OCCLUDERS, OCCLUSION, PRESET_EVALUATES, PRESETS,
                       PROBE_COUNTS, PROJECTIONS, RANGES, TWO_SIDED, UP_CHOICES,
                       UV_MODES, VERTEX_FITS, load_toml, resolve_settings)
from aobake.core.settings import COMPRESSIONS, UDIM_PATTERNS
from aobake.tools.console import fail, info_lines, peak_memory_mib, print_bake
from aobake.tools.preview import VIEWS
from aobake.io.files import check_folder, commit_files


def _range(name):
    low, high = RANGES[name]
    return click.IntRange(int(low), int(high)) if name in INTEGERS else click.FloatRange(low, high)


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="aobake")
def main():
    """Bake ambient occlusion into game assets (calcAO over a signed distance field).

    \b
    Examples:
      aobake bake scene.glb scene_ao.glb
      aobake bake bunny.obj bunny_ao.glb --radius 0.05 --up +z --sky
      aobake bake assets/ -o baked/ -j 2 --texture 1024
      aobake preview scene_ao.glb -o scene_ao.png
      aobake info scene.glb
      aobake bench model.glb --texture 1024 --plot curve.png
    """


@main.command()
@click.argument("input", type=click.Path(path_type=Path))
@click.argument("output", type=click.Path(path_type=Path), required=False)
@click.option("-o", "--output", "output_option", type=click.Path(path_type=Path), default=None,
              help="Output file, or the output folder of a folder batch (the same as OUTPUT).")
@click.option("--radius", type=_range("radius"), default=None,
              help="AO radius in world units (distance of the last tap). [default: --radius-fraction of the "
                   "bbox diagonal]")
@click.option("--radius-fraction", type=_range("radius_fraction"), default=DEFAULTS.radius_fraction,
              show_default=True, help="AO radius as a fraction of the scene's bounding-box diagonal.")
@click.option("--taps", type=_range("taps"), default=DEFAULTS.taps, show_default=True,
              help="Samples along the normal (5 = the original calcAO).")
@click.option("--falloff", type=_range("falloff"), default=DEFAULTS.falloff, show_default=True,
              help="Weight factor from one tap to the next.")
@click.option("--strength", type=_range("strength"), default=DEFAULTS.strength, show_default=True,
              help="ao = clamp(1 - strength * occlusion).")
@click.option("--sky/--no-sky", default=DEFAULTS.sky, show_default=True,
              help="Multiply by the sky term 0.5 + 0.5 n.up (a lighting choice, off for plain AO).")
@click.option("--up", type=click.Choice(UP_CHOICES), default=DEFAULTS.up, show_default=True,
              help="Up axis of the sky term (+y is glTF's; many OBJ/STL files are +z).")
@click.option("--quality", type=click.Choice(tuple(PRESETS)), default=None,
              help="A preset from the accuracy study (docs/quality.md); explicit flags override it. "
                   + "; ".join(f"{name}: {what}" for name, what in PRESET_EVALUATES.items()) + ". " + HIDDEN_NOTE)
@click.option("--method", type=click.Choice(METHODS), default=DEFAULTS.method, show_default=True,
              help="auto: the grid, or the exact SDF at the taps where they are fewer than the grid's nodes "
                   "(small vertex bakes); grid: sparse trilinear SDF grid; exact: exact mesh SDF at every tap "
                   "(reference for the grid); raytrace: ray-traced AO with Embree (reference for calcAO); "
                   "cones: cones traced through the SDF, close to ray-traced AO without its noise.")
@click.option("--rays", type=_range("rays"), default=DEFAULTS.rays, show_default=True,
              help="Rays per sample with --method raytrace.")
@click.option("--cones", type=_range("cones"), default=DEFAULTS.cones, show_default=True,
              help="Cones per sample with --method cones.")
@click.option("--cone-steps", type=_range("cone_steps"), default=DEFAULTS.cone_steps, show_default=True,
              help="Field reads along each cone with --method cones.")
@click.option("--fit-rays", type=_range("fit_rays"), default=DEFAULTS.fit_rays, show_default=True,
              help="With --method cones: fit its AO per scene to ray tracing at this many rays on 2,048 samples "
                   "(monotone, checked on held-out samples); 0: the cones alone. --quality best: 256.")
@click.option("--hidden-rays", type=_range("hidden_rays"), default=None,
              help="Rays for each sample the field can't see (inside another solid, under a layer nearer than "
                   "the first tap), with --method auto, grid, exact or cones; 0: the field's own answer there. "
                   "[default: 16 per texel, 64 per vertex; --quality best: 64]")
@click.option("--probes", type=click.Choice([str(p) for p in PROBE_COUNTS]), default=str(DEFAULTS.probes),
              show_default=True, help="calcAO probes per sample: 1 along the normal, 5 or 9 spread over the "
                                      "hemisphere.")
@click.option("--cell-ratio", type=_range("cell_ratio"), default=DEFAULTS.cell_ratio, show_default=True,
              help="Grid cell size as a fraction of the radius (smaller: more accurate, slower).")
@click.option("--vertex-fit", type=click.Choice(VERTEX_FITS), default=DEFAULTS.vertex_fit, show_default=True,
              help="Vertex bakes: point = the AO at each vertex; least-squares = the values whose interpolation "
                   "over each triangle is nearest its AO (read at points over the triangles); auto = least squares "
                   "on parts whose triangles are large against the radius, points on dense meshes.")
@click.option("--encoding", type=click.Choice(ENCODINGS), default=DEFAULTS.encoding, show_default=True,
              help="Vertex AO in glTF: color (COLOR_0), uv (TEXCOORD_n + grey-ramp occlusionTexture), "
                   "attribute (_OCCLUSION).")
@click.option("--existing-color", type=click.Choice(EXISTING_COLOR), default=DEFAULTS.existing_color,
              show_default=True, help="With --encoding color, what to do with an existing COLOR_0 "
                                      "(the original is kept as the next COLOR_n).")
@click.option("--texture", type=_range("texture"), default=None, metavar="SIZE",
              help="Bake AO textures of SIZE x SIZE texels (one per material) instead of vertex AO.")
@click.option("--uv", type=click.Choice(UV_MODES + tuple(str(k) for k in range(8))), default=DEFAULTS.uv,
              show_default=True, help="Texture layout: auto (the first existing UV set that can carry a bake, "
                                      "else generated), existing (TEXCOORD_0 as it is), generate (xatlas), or a "
                                      "set index.")
@click.option("--format", "image_format", type=click.Choice(IMAGE_FORMATS), default=DEFAULTS.image_format,
              show_default=True, help="Texture file format; exr also writes a 16-bit PNG the glTF refers to.")
@click.option("--bit-depth", type=click.Choice([str(b) for b in BIT_DEPTHS]), default=str(DEFAULTS.bit_depth),
              show_default=True, help="PNG bits per channel.")
@click.option("--supersample", type=_range("supersample"), default=DEFAULTS.supersample, show_default=True,
              help="Average N x N samples per texel.")
@click.option("--padding", type=_range("padding"), default=None,
              help="Texels of dilation around charts (and gap between generated charts). "
                   "[default: max(2, SIZE / 128)]")
@click.option("--existing-occlusion", type=click.Choice(EXISTING_OCCLUSION), default=DEFAULTS.existing_occlusion,
              show_default=True, help="A material that already has an occlusion map: multiply it by the baked AO, "
                                      "replace it, keep it (that material is not baked), or stop with an error.")
@click.option("--udim-pattern", type=click.Choice(UDIM_PATTERNS), default=DEFAULTS.udim_pattern, show_default=True,
              help="A UDIM bake's tile files (UVs in tiles 1001, 1002, ...): mari (name.1001.png) or mudbox "
                   "(name_u1_v1.png).")
@click.option("--compress", type=click.Choice(COMPRESSIONS), default=DEFAULTS.compress, show_default=True,
              help="A glTF output's geometry: auto (as the input's: a Draco input gives a Draco output), none, "
                   "draco or meshopt.")
@click.option("--pack-orm", is_flag=True, default=DEFAULTS.pack_orm,
              help="Write AO into R of the material's metallicRoughness image (same UV set), keeping G and B.")
@click.option("--pack-into", type=click.Path(dir_okay=False), default=None, metavar="IMAGE",
              help="Also write AO into --channel of a copy of IMAGE (a packed map of the model's UVs: Unreal ORM "
                   "R, Unity HDRP mask map G), keeping its other channels; with an image OUTPUT, that copy is it.")
@click.option("--channel", type=click.Choice(CHANNELS), default=DEFAULTS.channel, show_default=True,
              help="The channel of --pack-into that takes the AO.")
@click.option("--include-unlit", is_flag=True, default=DEFAULTS.include_unlit,
              help="Bake maps for unlit (KHR_materials_unlit) materials too.")
@click.option("--blend-occludes", is_flag=True, default=DEFAULTS.blend_occludes,
              help="Alpha-blended primitives (glass, decals) cast occlusion too (by default they only receive it).")
@click.option("--inverted", type=click.Choice(INVERTED), default=DEFAULTS.inverted, show_default=True,
              help="A closed shell wound inside-out around other geometry (a room, a sky box): room = empty "
                   "inside; solid = solid, as its winding says.")
@click.option("--two-sided", type=click.Choice(TWO_SIDED), default=DEFAULTS.two_sided, show_default=True,
              help="Open sheets (cards, leaves, panes) get the mean AO of both sides: auto = those whose glTF "
                   "material is doubleSided; on = every sheet; off = along the normal only.")
@click.option("--device", type=click.Choice(("auto",) + tuple(registry.BACKENDS)), default=DEFAULTS.device,
              show_default=True, help="Where the field is built and the estimator runs: auto = an NVIDIA GPU where "
                                      "CuPy (aobake[cuda]) finds one, else the CPU.")
@click.option("--high", multiple=True, type=click.Path(path_type=Path), metavar="HIGH",
              help="Bake the AO of this high-poly source onto INPUT (a file, a folder of parts, or repeated: "
                   "several files). Parts pair by name (body_low / body_high).")
@click.option("--cage", type=click.Path(path_type=Path), default=None,
              help="High-to-low: project from this cage (INPUT's topology, pushed out) instead of along the normals.")
@click.option("--ray-front", type=click.FloatRange(0, None), default=None,
              help="High-to-low: how far projection rays reach out along the normal, world units. "
                   "[default: 5% of INPUT's bounding-box diagonal]")
@click.option("--ray-back", type=click.FloatRange(0, None), default=None,
              help="High-to-low: how far they reach behind the surface. [default: as --ray-front's]")
@click.option("--projection", type=click.Choice(PROJECTIONS), default=DEFAULTS.projection, show_default=True,
              help="High-to-low without a cage: the nearer hit of a ray each way along the normal, or the first "
                   "hit of one ray from --ray-front out, inward (as a cage's: Blender, Substance, Marmoset).")
@click.option("--occluders", type=click.Choice(OCCLUDERS), default=DEFAULTS.occluders, show_default=True,
              help="High-to-low: what casts occlusion.")
@click.option("--occlusion", type=click.Choice(OCCLUSION), default=DEFAULTS.occlusion, show_default=True,
              help="High-to-low: from the whole scene, or each bake group from its own parts (exploded assets).")
@click.option("--low-suffix", default=DEFAULTS.low_suffix, show_default=True,
              help="High-to-low: the name ending of low-poly parts, for pairing.")
@click.option("--high-suffix", default=DEFAULTS.high_suffix, show_default=True,
              help="High-to-low: the name ending of high-poly parts, for pairing.")
@click.option("--miss-map", type=click.Path(path_type=Path), default=None, metavar="PNG",
              help="High-to-low texture bakes: write where the projection hit (grey), fell back (yellow) or "
                   "missed (red).")
@click.option("--maps", default="ao", show_default=True, metavar="ao[,bent-normal][,thickness]",
              help="What to bake: AO, and beside it bent normals and thickness (each computed only when named; "
                   "see docs/maps.md).")
@click.option("--normal-format", type=click.Choice(NORMAL_FORMATS), default=DEFAULTS.normal_format,
              show_default=True, help="A bent normal map's space: tangent space with +Y green (opengl, glTF's), "
                                      "green flipped (directx), or the scene's own axes (object).")
@click.option("--thickness-distance", type=click.FloatRange(0, None, min_open=True), default=None, metavar="DIST",
              help="How far thickness reaches into the inside, world units; the map's white. [default: the AO radius]")
@click.option("--thickness-method", type=click.Choice(THICKNESS_METHODS), default=DEFAULTS.thickness_method,
              show_default=True, help="Thickness from the distance field (field) or ray traced (rays, the "
                                      "reference); auto = the field with calcAO and the cones on one closed "
                                      "solid, rays on open meshes, sheets, several parts and with --method "
                                      "raytrace.")
@click.option("--floor", default=str(DEFAULTS.floor), show_default=True, metavar="off|auto|HEIGHT",
              help="A floor plane that occludes (a prop's contact shadow): auto = under the lowest point, along --up.")
@click.option("--usd-variant", "usd_variants", multiple=True, metavar="SET=NAME",
              help="USD input: select NAME in the variant set SET on every prim that has that set (repeatable; "
                   "made in the stage's session layer: the files are not touched).")
@click.option("--usd-flatten", is_flag=True, default=DEFAULTS.usd_flatten,
              help="USD output: the composed stage flattened into the output layer, instead of a layer that "
                   "sublayers the input.")
@click.option("--usd-display-color", is_flag=True, default=DEFAULTS.usd_display_color,
              help="USD vertex bakes: also multiply the AO into primvars:displayColor (primvars:ao always).")
@click.option("--config", type=click.Path(path_type=Path), default=None,
              help="TOML file of settings (keys are the setting names, e.g. radius_fraction = 0.05); "
                   "flags override it.")
@click.option("--report", type=click.Path(path_type=Path), default=None,
              help="Write a JSON report (settings, counts, timings, AO min/mean/max, warnings).")
@click.option("--include", multiple=True, metavar="GLOB",
              help="Batch: bake only files matching GLOB (repeatable; '*.glb' matches at any depth, 'a/**' "
                   "under a/).")
@click.option("--exclude", multiple=True, metavar="GLOB", help="Batch: skip files matching GLOB (repeatable).")
@click.option("-j", "--jobs", type=click.IntRange(1, 256), default=None,
              help="Batch: worker processes. [default: the cores]")
@click.option("--force", is_flag=True, help="Batch: rebake files the manifest says are unchanged.")
@click.option("--fail-fast", is_flag=True, help="Batch: stop at the first failed file.")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Batch: run the files as tasks on this Dask scheduler (tcp://host:8786; needs aobake[cluster]).")
@click.option("--out-type", type=click.Choice(BATCH_OUTPUT_TYPES), default="glb", show_default=True,
              help="Batch: the output file type of each baked file.")
@click.option("--preview", "preview_png", type=click.Path(path_type=Path), default=None, metavar="PNG",
              help="After the bake, render the output's preview contact sheet (see 'aobake preview').")
@click.option("-v", "--verbose", is_flag=True, help="Show per-stage timings.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@click.pass_context
def bake(ctx, input, output, output_option, config, report, verbose, quiet, quality, include, exclude, jobs, force,
         fail_fast, scheduler, out_type, preview_png, high, cage, miss_map, **flags):
    """Bake AO of INPUT into OUTPUT (.glb, .gltf, .ply, or .usda/.usdc/.usdz of a USD INPUT): per vertex, or
    textures with --texture.

    glTF input keeps everything the bake does not touch; other formats become
    a new .glb/.gltf, or a .ply with vertex colours.  A texture bake wires one
    AO image per material in as its occlusionTexture.  A USD output is a new
    layer that sublayers INPUT unchanged: primvars:ao, or AO images wired into
    each UsdPreviewSurface's occlusion input (see docs/usd.md).

    \b
    Examples:
      aobake bake scene.glb scene_ao.glb
      aobake bake bunny.obj bunny_ao.glb --radius 0.05 --up +z
      aobake bake model.ply model_ao.ply --method exact
      aobake bake scene.gltf out.gltf --encoding uv --report out.json
      aobake bake crate.glb crate_ao.glb --texture 2048
      aobake bake crate.glb crate_ao.glb --texture 1024 --uv generate
      aobake bake statue.obj statue_ao.glb --texture 2048 --format exr --supersample 2
      aobake bake crate.glb crate_ao.glb --texture 2048 --pack-orm
      aobake bake model.glb out.glb --quality high
      aobake bake model.glb out.glb --method raytrace --rays 256
      aobake bake model.glb out.glb --method cones
      aobake bake prop.glb prop_ao.glb --floor auto
      aobake bake tractor.usda tractor_ao.usda --texture 1024
      aobake bake kit.usda kit_ao.usdz --usd-variant wheels=wheelRed

    High-to-low: the AO of a high-poly source (a sculpt, a scan), projected
    onto INPUT's texels or vertices.

    \b
      aobake bake crate_low.glb crate_ao.glb --high crate_high.obj --texture 2048
      aobake bake crate_low.glb crate_ao.glb --high parts/ --cage crate_cage.obj --texture 2048 --miss-map m.png

    INPUT may be a folder: every supported file under it is baked into the
    OUTPUT folder, mirroring the tree, skipping what is unchanged since its
    last bake (see docs/batches.md).  With --high HIGHS/, each file is baked
    high-to-low from the high-poly file it pairs with by name (x_low with
    x_high or x, in the same sub-folder).

    \b
      aobake bake assets/ -o baked/
      aobake bake assets/ -o baked/ --include '*.glb' --exclude 'wip/**' -j 2 --texture 1024
      aobake bake assets/ -o baked/ --config aobake.toml
      aobake bake assets/ -o baked/ --scheduler tcp://head:8786
      aobake bake lows/ -o baked/ --high highs/ --texture 2048
    """
    if output is not None and output_option is not None and output != output_option:
        raise click.UsageError("OUTPUT and -o/--output name different paths: give one")
    output = output if output is not None else output_option
    if output is None:
        raise click.UsageError("missing the output: give OUTPUT or -o/--output")
    batch_only = [name for name in ("include", "exclude", "jobs", "force", "fail_fast", "scheduler", "out_type")
                  if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE]
    if input.is_dir() and preview_png:
        raise click.UsageError("--preview renders one file; for a batch, run 'aobake preview' on the outputs")
    if input.is_dir() and (cage or miss_map):
        raise click.UsageError("--cage and --miss-map are for one low-poly file; a folder batch takes --high HIGHS/")
    if input.is_dir() and high and (len(high) > 1 or not high[0].is_dir()):
        raise click.UsageError(f"a folder batch pairs its files with those of one --high folder "
                               f"(x_low with x_high): {', '.join(map(str, high))} is not one folder")
    if not input.is_dir() and batch_only:
        raise click.UsageError(f"--{batch_only[0].replace('_', '-')} is for folder batches; {input} is not a folder")
    if scheduler and jobs:
        raise click.UsageError("--scheduler and -j/--jobs can not be used together: the cluster's workers do the work")
    explicit = {name for name in flags if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE}
    conflict = flag_conflict(explicit, flags, quality)
    if conflict:
        raise click.UsageError(conflict)
    try:
        overrides = {name: flags[name] for name in explicit}
        for name in ("bit_depth", "probes"):
            if name in overrides:
                overrides[name] = int(overrides[name])
        if input.is_dir():
            from aobake.tools.batch_cli import run_folder

            sys.exit(run_folder(input, output, config=config, quality=quality, flags=overrides, include=include,
                                exclude=exclude, workers=jobs, scheduler=scheduler, force=force,
                                fail_fast=fail_fast, out_type=out_type, report=report, verbose=verbose,
                                quiet=quiet, high_root=high[0] if high else None))
        settings = resolve_settings([(str(config), load_toml(config))] if config else [], quality, overrides)
        for path in [p for p in (report, preview_png, miss_map) if p]:
            check_folder(path)  # before the bake: a bad --report must not leave a lone output
    except AobakeError as exc:
        fail(exc)

    from aobake import bake as run_bake  # the Python API: the command line is one of its callers

    def progress(stage, message):
        if verbose and not quiet:
            click.echo(f"[{stage}] {message}", err=True)

    started = time.perf_counter()
    try:
        result = run_bake(input, output, settings, high=list(high) or None, cage=cage, miss_map=miss_map,
                          progress=progress)
    except AobakeError as exc:
        fail(exc)
    except Exception as exc:  # a bug: say so, with the traceback under -v
        if verbose:
            traceback.print_exc()
        click.echo(f"error: {input}: internal error ({type(exc).__name__}: {exc}); please report it", err=True)
        sys.exit(EXIT_FAILED)
    total = time.perf_counter() - started
    if not quiet:
        print_bake(result, output, total, verbose)
    if preview_png:
        from aobake.tools.preview import preview

        try:
            preview(output, preview_png, up=settings.up_vector)
        except AobakeError as exc:
            fail(exc)
        if not quiet:
            click.echo(f"wrote {preview_png}", err=True)
    if report:
        data = result.to_dict()
        data["timings"]["total"] = total
        data["peak_mib"] = peak_memory_mib()
        try:
            commit_files({Path(report): json.dumps(data, indent=2).encode()}, protected=[input])
        except OutputError as exc:
            fail(exc)


@main.command()
@click.argument("input", type=click.Path(path_type=Path))
@click.option("--texture", type=_range("texture"), default=None, metavar="SIZE",
              help="Study a texture bake of SIZE^2 (errors per covered texel) instead of a vertex bake.")
@click.option("--rays", "reference_rays", type=_range("rays"), default=1024, show_default=True,
              help="Rays per sample of the ray-traced reference.")
@click.option("--quick", is_flag=True, help="A reduced sweep (4 settings).")
@click.option("--plot", type=click.Path(path_type=Path), default=None,
              help="Write the error-versus-time plot (PNG; needs aobake[study]).")
@click.option("--json", "json_out", type=click.Path(path_type=Path), default=None,
              help="Write every figure as JSON.")
def bench(input, texture, reference_rays, quick, plot, json_out):
    """Measure what accuracy costs on INPUT: time, memory and error of each setting.

    Errors against the exact-SDF evaluation of the same formula (the grid's
    error) and against ray-traced AO with the same radius (calcAO's own), on
    the same samples; cost in a fresh process per setting.

    \b
    Examples:
      aobake bench model.glb
      aobake bench model.glb --texture 1024 --plot curve.png
    """
    from aobake.tools.study import study, sweep, table

    try:
        for path in [p for p in (plot, json_out) if p]:
            check_folder(path)
        result = study(input, texture=texture, configs=sweep(bool(texture), quick), reference_rays=reference_rays,
                       progress=lambda message: click.echo(message, err=True))
        if plot:
            from aobake.tools.study import plot as draw

            draw([result], plot)
        if json_out:
            commit_files({Path(json_out): json.dumps(result, indent=2).encode()}, protected=[input])
    except AobakeError as exc:
        fail(exc)
    click.echo(table(result))


@main.command()
@click.argument("input", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The contact sheet (PNG).")
@click.option("--compare", type=click.Path(path_type=Path), default=None,
              help="A reference file of the same model: AO side by side, with a difference panel.")
@click.option("--size", type=click.IntRange(64, 4096), default=512, show_default=True, help="Pixels per panel side.")
@click.option("--views", default="front,back,top", show_default=True,
              help=f"Comma-separated views, from: {', '.join(VIEWS)}.")
@click.option("--up", type=click.Choice(UP_CHOICES), default=DEFAULTS.up, show_default=True,
              help="Up axis for the sky light and the framing.")
@click.option("--map", "map_name", type=click.Choice(("ao", "bent-normal", "thickness")), default="ao",
              show_default=True, help="The map the first panel shows (a bake with --maps wrote it).")
@click.option("--json", "as_json", is_flag=True, help="Print what was rendered as JSON.")
def preview(input, output, compare, size, views, up, map_name, as_json):
    """Render what a viewer shows of INPUT: AO alone, sky light and back light without and with AO.

    AO is read as a viewer reads it: the material's occlusionTexture through its
    UV set, or COLOR_0; the asset's base colour is applied.  Headless (Embree).

    \b
    Examples:
      aobake preview baked.glb -o baked.png
      aobake preview model.glb -o compare.png --compare reference.glb
      aobake preview baked.glb -o big.png --size 1024 --views front,side
      aobake preview baked.glb -o thick.png --map thickness
    """
    from aobake.tools.preview import preview as render_preview

    names = [v.strip() for v in views.split(",") if v.strip()]
    bad = [v for v in names if v not in VIEWS]
    if bad or not 1 <= len(names) <= len(VIEWS):
        raise click.UsageError(f"--views {views!r}: give 1 to {len(VIEWS)} of {', '.join(VIEWS)}")
    try:
        settings = DEFAULTS.replace(up=up)
        if map_name != "ao" and compare:
            raise click.UsageError("--map shows one file's map; --compare compares AO: drop one of them")
        stats = render_preview(input, output, views=names, size=size, up=settings.up_vector, compare=compare,
                               map=map_name)
    except AobakeError as exc:
        fail(exc)
    if as_json:
        click.echo(json.dumps(stats, indent=2))
    else:
        line = f"wrote {output}: {len(names)} view(s) of {input}, AO from {', '.join(stats['ao_sources'])}"
        if compare:
            line += (f"; vs {compare}: mean |dAO| {stats['mean_abs_difference']:.4f}, "
                     f"p99 {stats['p99_abs_difference']:.4f}")
        click.echo(line)


@main.command()
@click.argument("input", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--usd-variant", "usd_variants", multiple=True, metavar="SET=NAME",
              help="USD input: compose it with this variant selection (as 'aobake bake' does).")
def info(input, as_json, usd_variants):
    """Show what the baker sees in INPUT: nodes, primitives, triangles, bbox, UV sets, watertight, problems;
    for USD, the composed meshes, the variants selected and the stage's units.

    \b
    Examples:
      aobake info scene.glb
      aobake info tractor.usda --usd-variant wheels=wheelRed
    """
    from aobake.core.checks import usd_variants_value
    from aobake.tools.info import describe

    try:
        variants = dict(item.split("=", 1) for item in usd_variants_value(usd_variants))
        data = describe(input, variants)
    except AobakeError as exc:
        fail(exc)
    click.echo(json.dumps(data, indent=2) if as_json else "\n".join(info_lines(data)))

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


def run() -> None:
    """The console entry point: ``main``, then an exit that skips the interpreter's teardown.

    Tearing down the libraries a bake loads (numba, llvmlite, scipy, trimesh) took 0.2 s after every
    command (of the 69k bunny's 1.8 s bake).  Nothing is left for it to do: a command returns only after
    every output is committed (renamed into place) and its worker pools and cluster client are closed.
    The process's malloc keeps freed memory for reuse and numpy's arrays take small pages
    (``budget.tune_command_line``).
    """
    from aobake.core.budget import tune_command_line

    tune_command_line()
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    if code is not None and not isinstance(code, int):
        click.echo(code, err=True)
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


if __name__ == "__main__":
    run()
