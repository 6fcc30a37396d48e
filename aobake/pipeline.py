"""The whole bake, end to end: load -> [uv] -> samples -> sdf -> ao -> write.

A vertex bake samples the vertices; a texture bake (``settings.texture``)
first chooses or generates the UV layout of each AO image, then samples its
texels.  Neither computes what it won't write: a vertex bake never unwraps,
a texture bake never evaluates per-vertex AO.  The SDF stage comes after the
samples because it computes values only in the cells the samples' taps land
in (design-notes.md, the band argument).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__
from .ao import calc_ao, tap_heights
from .load import Scene, load_scene
from .samples import vertex_samples
from .raytrace import raytrace_ao
from .sdf import ExactSdf, inverted_shells, sample_grid, thin_wall_share
from .settings import DEFAULTS, BakeSettings
from .texels import ao_images, texel_samples
from .uv import plan_uvs
from .write import check_output, write_output
from .write_texture import write_texture_output

Progress = Callable[[str, str], None]  # (stage, message)
THIN_WALL_WARNING = 0.01  # share of checked taps on the wrong side of a thin wall that earns a warning


@dataclass(frozen=True)
class BakeReport:
    """What a bake did: settings, counts, per-stage seconds, AO statistics, warnings, files,
    and for a texture bake which UV layout each image used and why."""

    input: str
    outputs: tuple[str, ...]
    settings: dict
    radius: float
    counts: dict
    timings: dict
    ao: dict
    warnings: tuple[str, ...]
    changes: tuple[str, ...]
    uv: tuple[dict, ...] = ()
    version: str = __version__

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def bake(input_path: str | Path, output_path: str | Path, settings: BakeSettings = DEFAULTS,
         progress: Progress | None = None) -> BakeReport:
    """Bake AO of ``input_path`` into ``output_path``: per vertex, or textures with ``settings.texture``."""
    clock = _Clock(progress or (lambda stage, message: None))
    output_path = Path(output_path)
    check_output(Path(input_path), output_path, texture=settings.texture is not None)
    with clock("load"):
        scene = load_scene(input_path)
    radius = resolve_radius(settings, scene)
    plan = texels = None
    if settings.texture:
        with clock("uv"):
            plan = plan_uvs(scene, settings)
    with clock("samples"):
        samples = vertices = vertex_samples(scene)
        if plan:
            texels = texel_samples(scene, plan, vertices.normals, settings.supersample)
            samples = texels.samples
    with clock("sdf"):
        occluders = scene.occluder_faces(settings.blend_occludes)
        rooms = inverted_shells(scene) if settings.inverted == "room" else ()
        solid = scene.occluder_faces(settings.blend_occludes, exclude=rooms)
        exact = field = None if settings.method == "raytrace" else ExactSdf(scene.vertices, occluders, solid)
        thin = 0.0
        if settings.method == "grid" and samples.active.any():
            on = samples.active
            field = sample_grid(exact, samples.points[on], samples.normals[on], radius, settings.taps,
                                settings.probes, settings.cell_ratio)
            thin = thin_wall_share(exact, field, samples.points[on], samples.normals[on],
                                   tap_heights(radius, settings.taps))
    with clock("ao"):
        if settings.method == "raytrace":  # the reference: ray-traced AO instead of calcAO
            result = raytrace_ao(scene.vertices, occluders, samples.points, samples.normals, radius,
                                 settings.rays, samples.active)
        else:
            result = calc_ao(field, samples.points, samples.normals, radius, taps=settings.taps,
                             falloff=settings.falloff, strength=settings.strength, sky=settings.sky,
                             up=settings.up_vector, active=samples.active, probes=settings.probes)
    with clock("write"):
        if plan:
            images = ao_images(texels, result.ao, plan, settings.texture_padding)
            written = write_texture_output(scene, plan, images, output_path, settings, vertices.normals)
        else:
            written = write_output(scene, result.ao, output_path, settings, samples.normals)
    return _report(scene, samples, exact, field, result, written, settings, radius, clock.times, plan, rooms, thin)


def resolve_radius(settings: BakeSettings, scene: Scene) -> float:
    """The AO radius in world units: ``radius``, or ``radius_fraction`` of the bbox diagonal."""
    return float(settings.radius) if settings.radius is not None else settings.radius_fraction * scene.diagonal


def _report(scene, samples, exact, field, result, written, settings, radius, times, plan, rooms,
            thin) -> BakeReport:
    active = samples.active
    values = result.ao[active] if active.any() else np.ones(1)
    counts = {"parts": len(scene.parts), "triangles": int(len(scene.faces)), "vertices": int(len(scene.vertices)),
              "samples": int(active.sum()), "field_evaluations": int(result.evaluations),
              "early_stops": int(result.stopped)}
    if exact is not None:
        counts["exact_sdf_queries"] = int(exact.queries)
    if field is not exact:
        counts.update(grid_nodes_computed=field.computed, grid_nodes_dense=field.dense,
                      grid_cell=field.cell, grid_shape=list(field.shape))
    if plan is not None:
        counts["images"] = len(plan.groups)
    warnings = list(scene.warnings) + (list(plan.notes) if plan else []) + list(written.warnings)
    for i in rooms:
        warnings.append(f"{scene.parts[i].name}: a closed shell wound inside-out (its normals point into it): "
                        f"taken as a room, empty inside (--inverted solid keeps it solid)")
    if thin > THIN_WALL_WARNING:
        warnings.append(f"{100 * thin:.1f}% of sampled taps read the wrong side of walls thinner than a grid cell "
                        f"(or of open sheets) "
                        f"({field.cell:.3g}): --cell-ratio {settings.cell_ratio / 2:.3g}, --quality high or "
                        f"--method exact resolves them")
    if samples.repaired:
        warnings.append(f"{samples.repaired} vertex normals were zero or not finite: recomputed from faces")
    if samples.unusable:
        warnings.append(f"{samples.unusable} vertices touch only zero-area faces: no normal, AO left at 1")
    return BakeReport(
        input=str(scene.source), outputs=tuple(str(p) for p in written.files), settings=settings.to_dict(),
        radius=radius, counts=counts, timings=dict(times),
        ao={"min": float(values.min()), "mean": float(values.mean()), "max": float(values.max())},
        warnings=tuple(warnings), changes=written.changes,
        uv=tuple(g.describe() for g in plan.groups) if plan else ())


class _Clock:
    """Times named stages and reports each start through ``progress``."""

    def __init__(self, say: Progress):
        self.say = say
        self.times: dict[str, float] = {}

    def __call__(self, stage: str):
        clock = self

        class _Stage:
            def __enter__(self):
                clock.say(stage, "start")
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):
                clock.times[stage] = time.perf_counter() - self.t0

        return _Stage()
