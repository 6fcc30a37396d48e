"""What the commands print: a bake's summary, ``info``'s description, errors, and the process's peak memory.

``cli.py`` declares the commands and their options and checks how flags combine; this module turns what a
command got back (a ``BakeReport``, ``info.describe``'s dict, an ``AobakeError``) into the lines a user
reads: results on stdout, warnings, progress and per-stage figures on stderr.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from aobake.core.errors import AobakeError


def print_bake(result, output, total: float, verbose: bool) -> None:
    """A bake's warnings, its per-stage figures (``verbose``), its maps' layouts, and the summary line."""
    for warning in result.warnings:
        click.echo(f"warning: {warning}", err=True)
    c = result.counts
    if verbose:
        click.echo(f"  device: {c.get('device', 'cpu')} (--device {result.settings.get('device', 'auto')})", err=True)
    if c.get("on_cpu"):  # (one line, verbose or not: a GPU bake says what it left to the CPU)
        click.echo(f"  on the CPU with --device {c['device']}: {', '.join(c['on_cpu'])}", err=True)
    if verbose:
        for stage, seconds in result.timings.items():
            click.echo(f"  {stage:<8} {seconds:8.3f} s", err=True)
        if "grid_nodes_computed" in c:
            click.echo(f"  grid: {c['grid_nodes_computed']:,} of {c['grid_nodes_dense']:,} nodes computed "
                       f"({100 * c['grid_nodes_computed'] / max(c['grid_nodes_dense'], 1):.1f}%)", err=True)
        elif c.get("tap_field"):
            click.echo(f"  sdf: {c['sdf_values_computed']:,} taps evaluated exactly (a grid would compute "
                       f"{c['grid_nodes_avoided']:,} of {c['grid_nodes_dense']:,} nodes)", err=True)
        if "vertex_fit" in c:
            click.echo(f"  vertex fit: {vertex_fit_line(c)} (--vertex-fit {c['vertex_fit_setting']})", err=True)
        if c.get("hidden_samples_ray_traced"):
            click.echo(f"  hidden from the field, ray traced: {c['hidden_samples_ray_traced']:,} samples", err=True)
        for fit in c.get("fits", ()):
            click.echo(f"  fit to {fit['rays']}-ray AO on {fit['samples']:,} samples: held-out error "
                       f"{fit['held_out_mae_before']:.4f} -> {fit['held_out_mae_after']:.4f}, "
                       + ("applied" if fit["applied"] else "not applied (no better: the cones kept as they are)"),
                       err=True)
    for group in result.uv:
        click.echo(f"  {group['image']}: {group['size'][0]}x{group['size'][1]} on {group['uv']}: " +
                   "; ".join(m["reason"] for m in group["materials"]), err=True)
    a = result.ao
    what = "texel samples" if result.settings.get("texture") else "vertices"
    click.echo(f"wrote {output}: {c['samples']:,} {what}, radius {result.radius:.4g}, "
               f"AO min/mean/max {a['min']:.3f}/{a['mean']:.3f}/{a['max']:.3f}, {total:.2f} s")


def vertex_fit_line(counts: dict) -> str:
    """Which fit a vertex bake ran, in words: least squares on how many parts and surface samples, or
    point samples."""
    parts, fitted = len(counts["vertex_fit_parts"]), counts["least_squares_parts"]
    if not fitted:
        return f"point samples on {'the part' if parts == 1 else f'all {parts} parts'}"
    where = "the part" if parts == 1 else f"{fitted} of {parts} parts"
    return f"least squares on {where}, over {counts['surface_samples']:,} surface samples" + \
        (", point samples on the rest" if fitted < parts else "")


def usd_lines(usd: dict) -> list[str]:
    """``aobake info``'s lines on a composed USD stage."""
    lines = [f"  USD:         upAxis {usd['up_axis']}, metersPerUnit {usd['meters_per_unit']:g} (loaded in metres, "
             f"+Y up); {usd['prims']} prims composed, default prim {usd['default_prim'] or '(none)'}"]
    if usd["variants"]:
        lines.append("  variants:    " + "; ".join(f"{v['prim']} {v['set']}={v['selection'] or '(none)'}"
                                                    for v in usd["variants"]))
    lines.append(f"  meshes:      {len(usd['meshes'])}")
    for m in usd["meshes"]:
        extra = ([f"{m['subdivision']} subdivision: baked at its cage"] if m["subdivision"] != "none" else []) + \
                (["skinned: bind pose"] if m["skinned"] else []) + \
                ([f"instanced by {m['instanced']}"] if m["instanced"] else [])
        lines.append(f"    {m['path']}: {m['points']:,} points, st sets {', '.join(m['uv_sets']) or '(none)'}, "
                     f"materials {', '.join(m['materials'])}" + (f"; {'; '.join(extra)}" if extra else ""))
    return lines


def info_lines(data: dict) -> list[str]:
    """``aobake info``'s text for ``info.describe``'s dict."""
    from aobake.sampling.uv import CHECK_RESOLUTION

    lines = [f"{data['file']} ({data['format']})"]
    if data.get("fbx_settings"):
        lines.append(f"  FBX:         {data['fbx_settings']} (as the file says; loaded in metres, +Y up)")
    if data.get("usd"):
        lines.extend(usd_lines(data["usd"]))
    elif data["nodes"] is not None:
        lines.append(f"  nodes:       {data['nodes']}")
    if data.get("compression"):
        lines.append(f"  geometry:    {' and '.join(data['compression'])}-compressed (decoded; a glTF output keeps "
                     f"it: --compress)")
    lines.append(f"  parts:       {len(data['parts'])}")
    for p in data["parts"]:
        flags = [f"{p['uv_sets']} UV set(s)"] + (["double-sided"] if p["double_sided"] else []) + \
                (["mirrored transform"] if p["mirrored"] else [])
        lines.append(f"    {p['name']}: {p['triangles']:,} triangles, {p['vertices']:,} vertices, {', '.join(flags)}")
    lines.append(f"  triangles:   {data['triangles']:,}")
    lines.append(f"  vertices:    {data['vertices']:,}")
    lo, hi = data["bbox_min"], data["bbox_max"]
    lines.append(f"  bbox:        [{', '.join(f'{x:.4g}' for x in lo)}] .. [{', '.join(f'{x:.4g}' for x in hi)}] "
                 f"(diagonal {data['bbox_diagonal']:.4g})")
    lines.append(f"  watertight:  {'yes' if data['watertight'] else 'no'}; winding consistent: "
                 f"{'yes' if data['winding_consistent'] else 'no'}; bodies: {data['bodies']}")
    lines.append(f"  texture bake (--uv auto, checked at {CHECK_RESOLUTION}^2):")
    for group in data["texture_uv"]:
        for m in group["materials"]:
            label = "no material" if m["material"] is None else f"material {m['material']}"
            lines.append(f"    {label}: {group['uv']}: {m['reason']}")
    lines += [f"    {note}" for note in data["texture_notes"]]
    lines.append("  problems:    " + ("none" if not data["problems"] else ""))
    lines += [f"    - {problem}" for problem in data["problems"]]
    return lines


def fail(exc: AobakeError):
    """Print ``exc`` as a one-line error and exit with its code."""
    click.echo(f"error: {exc}", err=True)
    sys.exit(exc.exit_code)


def peak_memory_mib() -> float:
    """This process's peak resident memory in MiB: VmHWM (Linux; reset by exec, so a child started by a
    large parent reports its own), else getrusage's ru_maxrss."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024) if sys.platform == "darwin" else peak / 1024
