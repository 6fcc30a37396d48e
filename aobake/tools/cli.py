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

from aobake.core.version import __version__
from aobake.core.errors import EXIT_FAILED, AobakeError, OutputError
from aobake.core.settings import DEFAULTS, UP_CHOICES, load_toml, resolve_settings
from aobake.tools.bake_options import setting_range, bake_options, flag_conflict
from aobake.tools.console import fail, info_lines, peak_memory_mib, print_bake
from aobake.tools.preview import VIEWS
from aobake.io.files import check_folder, commit_files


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
      aobake view scene_ao.glb
      aobake info scene.glb
      aobake bench model.glb --texture 1024 --plot curve.png
    """


@main.command()
@click.argument("input", type=click.Path(path_type=Path))
@click.argument("output", type=click.Path(path_type=Path), required=False)
@bake_options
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
@click.option("--texture", type=setting_range("texture"), default=None, metavar="SIZE",
              help="Study a texture bake of SIZE^2 (errors per covered texel) instead of a vertex bake.")
@click.option("--rays", "reference_rays", type=setting_range("rays"), default=1024, show_default=True,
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
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--compare", type=click.Path(path_type=Path), default=None,
              help="A second bake of the same model: side by side, split by a slider, or the |difference|.")
@click.option("--port", type=click.IntRange(0, 65535), default=8080, show_default=True,
              help="The port to serve on (0: any free one; a taken one: the next free one).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="The address to serve on (0.0.0.0: every interface, for another machine to look).")
@click.option("--no-browser", is_flag=True, help="Print the URL and open no browser.")
@click.option("--up", type=click.Choice(UP_CHOICES), default=DEFAULTS.up, show_default=True,
              help="Up axis for the sky light and the orbit.")
def view(file, compare, port, host, no_browser, up):
    """Look at a baked glTF (or a map alone, through its bake's --report JSON) in a web viewer on this
    machine, until Ctrl-C.

    Orbit and zoom; AO on, off and alone; the calcAO demo's sky light and back
    light, each alone or together; bent normals and thickness where baked.
    With --compare, two bakes side by side, split by a slider, or their
    |difference| as a heat map.  Works offline (needs aobake[view]).

    \b
    Examples:
      aobake view baked.glb
      aobake view baked.glb --compare reference.glb
      aobake view baked.glb --no-browser --port 8090
      aobake view crate_report.json
    """
    from aobake.tools.view.server import serve

    try:
        code = serve(file, compare, host=host, port=port, open_browser=not no_browser,
                     up=DEFAULTS.replace(up=up).up_vector, echo=click.echo)
    except AobakeError as exc:
        fail(exc)
    except KeyboardInterrupt:  # Ctrl-C while the files were still being read: nothing was served
        click.echo("aobake view: interrupted", err=True)
        sys.exit(130)
    click.echo("aobake view: stopped", err=True)
    sys.exit(code)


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
