"""What a bake did (``BakeReport``), and the clock that times its stages."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from aobake.core.version import __version__

Progress = Callable[[str, str], None]  # (stage, message)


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


def make_report(scene, samples, occlusions, result, written, settings, radius, times, plan, extra=None,
                notes=()) -> BakeReport:
    """What the bake did; ``occlusions``: the SDF stage's output (one, or one per bake group), ``extra``
    counts and ``notes`` (warnings) of stages beside the usual ones (the projection)."""
    occlusions = occlusions if isinstance(occlusions, (list, tuple)) else [occlusions]
    active = samples.active
    values = result.ao if active.all() and len(active) else result.ao[active] if active.any() else np.ones(1)
    counts = {"parts": len(scene.parts), "triangles": int(len(scene.faces)), "vertices": int(len(scene.vertices)),
              "samples": int(active.sum()), "field_evaluations": int(result.evaluations),
              "early_stops": int(result.stopped), "hidden_samples_ray_traced": int(result.hidden), **_summed([o.counts() for o in occlusions]), **(extra or {})}
    if result.fits:
        counts["fits"] = list(result.fits)
    if plan is not None:
        counts["images"] = len(plan.groups)
    warnings = list(scene.warnings) + (list(plan.notes) if plan else []) + list(written.warnings)
    warnings += [w for o in occlusions for w in o.warnings(scene, settings)] + list(notes)
    if samples.repaired:
        warnings.append(f"{samples.repaired} vertex normals were zero or not finite: recomputed from faces")
    if samples.unusable:
        warnings.append(f"{samples.unusable} vertices touch only zero-area faces: no normal, AO left at 1")
    return BakeReport(
        input=str(scene.source), outputs=tuple(str(p) for p in written.files), settings=settings.to_dict(),
        radius=radius, counts=counts, timings=dict(times),
        ao=_summary(values),
        warnings=tuple(warnings), changes=written.changes,
        uv=tuple(g.describe() for g in plan.groups) if plan else ())


class Clock:
    """Times named stages (``with clock("sdf"): ...``) and reports each start through ``progress``."""

    def __init__(self, say: Progress | None = None):
        self.say = say or (lambda stage, message: None)
        self.times: dict[str, float] = {}

    def __call__(self, stage: str):
        clock = self

        class _Stage:
            def __enter__(self):
                clock.say(stage, "start")
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):  # (a stage run once a bake group adds up)
                clock.times[stage] = clock.times.get(stage, 0.0) + time.perf_counter() - self.t0

        return _Stage()


def _summed(counts: list[dict]) -> dict:
    """The first dict, with every integer count added up over the others (bake groups' fields)."""
    out = dict(counts[0])
    for other in counts[1:]:
        for key, value in other.items():
            if isinstance(value, int) and not isinstance(value, bool) and isinstance(out.get(key), int):
                out[key] += value
    return out


def _summary(values: np.ndarray) -> dict:
    """min, mean and max of the AO values, the mean kept between them (numpy's mean of values equal to
    the last bits can round past the max: the alligator's 3,208 values of 1 - 7e-9)."""
    lo, hi = float(values.min()), float(values.max())
    return {"min": lo, "mean": min(max(float(values.mean()), lo), hi), "max": hi}
