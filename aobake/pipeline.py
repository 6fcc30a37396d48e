"""The whole bake, end to end: load -> samples -> sdf -> ao -> write.

The SDF stage comes after the samples because it computes values only in the
cells the samples' taps land in (design-notes.md, the band argument).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__
from .ao import calc_ao, tap_points
from .load import Scene, load_scene
from .samples import vertex_samples
from .sdf import ExactSdf, build_grid
from .settings import DEFAULTS, BakeSettings
from .write import check_output, write_output

Progress = Callable[[str, str], None]  # (stage, message)


@dataclass(frozen=True)
class BakeReport:
    """What a bake did: settings, counts, per-stage seconds, AO statistics, warnings, files."""

    input: str
    outputs: tuple[str, ...]
    settings: dict
    radius: float
    counts: dict
    timings: dict
    ao: dict
    warnings: tuple[str, ...]
    changes: tuple[str, ...]
    version: str = __version__

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def bake(input_path: str | Path, output_path: str | Path, settings: BakeSettings = DEFAULTS,
         progress: Progress | None = None) -> BakeReport:
    """Bake per-vertex AO of ``input_path`` into ``output_path``."""
    say = progress or (lambda stage, message: None)
    clock = _Clock(say)
    check_output(Path(input_path), Path(output_path))
    with clock("load"):
        scene = load_scene(input_path)
    radius = resolve_radius(settings, scene)
    with clock("samples"):
        samples = vertex_samples(scene)
    with clock("sdf"):
        exact = ExactSdf(scene.vertices, scene.faces)
        field = exact
        if settings.method == "grid":
            taps = tap_points(samples.points[samples.active], samples.normals[samples.active], radius, settings.taps)
            field = build_grid(exact, taps, settings.cell_ratio * radius)
    with clock("ao"):
        result = calc_ao(field, samples.points, samples.normals, radius, taps=settings.taps,
                         falloff=settings.falloff, strength=settings.strength, sky=settings.sky,
                         up=settings.up_vector, active=samples.active)
    with clock("write"):
        written = write_output(scene, result.ao, Path(output_path), settings, samples.normals)
    return _report(scene, samples, exact, field, result, written, settings, radius, clock.times)


def resolve_radius(settings: BakeSettings, scene: Scene) -> float:
    """The AO radius in world units: ``radius``, or ``radius_fraction`` of the bbox diagonal."""
    return float(settings.radius) if settings.radius is not None else settings.radius_fraction * scene.diagonal


def _report(scene, samples, exact, field, result, written, settings, radius, times) -> BakeReport:
    active = samples.active
    values = result.ao[active] if active.any() else np.ones(1)
    counts = {"parts": len(scene.parts), "triangles": int(len(scene.faces)), "vertices": int(len(scene.vertices)),
              "samples": int(active.sum()), "field_evaluations": int(result.evaluations),
              "early_stops": int(result.stopped), "exact_sdf_queries": int(exact.queries)}
    if field is not exact:
        counts.update(grid_nodes_computed=field.computed, grid_nodes_dense=field.dense,
                      grid_cell=field.cell, grid_shape=list(field.shape))
    warnings = list(scene.warnings) + list(written.warnings)
    if samples.repaired:
        warnings.append(f"{samples.repaired} vertex normals were zero or not finite: recomputed from faces")
    if samples.unusable:
        warnings.append(f"{samples.unusable} vertices touch only zero-area faces: no normal, AO left at 1")
    return BakeReport(
        input=str(scene.source), outputs=tuple(str(p) for p in written.files), settings=settings.to_dict(),
        radius=radius, counts=counts, timings=dict(times),
        ao={"min": float(values.min()), "mean": float(values.mean()), "max": float(values.max())},
        warnings=tuple(warnings), changes=written.changes)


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
