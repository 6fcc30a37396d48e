"""The whole bake, end to end: load -> [uv] -> samples -> field -> ao -> write.

A vertex bake samples the vertices; a texture bake (``settings.texture``) first chooses or generates the
UV layout of each AO image, then samples its texels.  Neither computes what it won't write: a vertex bake
never unwraps, a texture bake never evaluates per-vertex AO.  The field comes after the samples because
values are computed only in the cells the samples' taps land in (design-notes.md, the band argument).
The backend (``settings.backend``) builds the field and runs the estimator ``settings.method`` names.

``bake`` writes the result; ``compute_ao`` returns it as arrays (``Baked``) and writes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aobake.backends import backend
from aobake.core import registry
from aobake.core.errors import SettingsError
from aobake.core.settings import DEFAULTS, FIELDS, BakeSettings, settings_from_mapping
from aobake.estimators.base import evaluate
from aobake.io.files import Written, check_output
from aobake.io.load import load_scene
from aobake.io.scene import Scene
from aobake.output.texture import write_texture_output
from aobake.output.vertex import write_output
from aobake.report import BakeReport, Clock, Progress, make_report
from aobake.sampling.texels import AoImage, ao_images, texel_samples
from aobake.sampling.uv import UvPlan, plan_uvs
from aobake.sampling.vertices import Samples, vertex_samples

__all__ = ["Baked", "BakeReport", "bake", "compute_ao", "resolve_radius"]


def bake(input_path: str | Path, output_path: str | Path, settings: BakeSettings | None = None, *,
         progress: Progress | None = None, **changes) -> BakeReport:
    """Bake AO of ``input_path`` into ``output_path``: per vertex, or textures with ``texture=SIZE``.

    ``settings`` (default ``DEFAULTS``), then ``changes`` by field name (``quality="high"`` picks a preset
    first), e.g. ``bake("crate.glb", "crate_ao.glb", texture=1024)``.
    """
    settings = bake_settings(settings, changes)
    output_path = Path(output_path)
    check_output(Path(input_path), output_path, texture=settings.texture is not None)
    clock = Clock(progress or (lambda stage, message: None))
    with clock("load"):
        scene = load_scene(input_path)
    baked = _compute(scene, settings, clock)
    with clock("write"):
        if baked.plan:
            written = write_texture_output(scene, baked.plan, baked.images, output_path, settings,
                                           baked.vertex_normals)
        else:
            written = write_output(scene, baked.vertex_ao, output_path, settings, baked.vertex_normals)
    return baked.report(written, clock)


def compute_ao(source: str | Path | Scene, settings: BakeSettings | None = None, *,
               progress: Progress | None = None, **changes) -> "Baked":
    """The AO of ``source`` (a file, or a loaded ``Scene``) as arrays; no file is read twice or written."""
    settings = bake_settings(settings, changes)
    clock = Clock(progress or (lambda stage, message: None))
    with clock("load"):
        scene = source if isinstance(source, Scene) else load_scene(source)
    baked = _compute(scene, settings, clock)
    return Baked(scene, baked.vertex_ao, baked.images, baked.report(Written((), (), ()), clock))


def _compute(scene: Scene, settings: BakeSettings, clock: Clock) -> "_Computed":
    radius = resolve_radius(settings, scene)
    runner = backend(settings.backend)
    estimator = runner.estimator(registry.METHODS[settings.method].estimator)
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
        occlusion = runner.build_field(scene, samples, radius, settings)
    with clock("ao"):
        result = evaluate(estimator, occlusion, samples, radius, settings)
        images = ao_images(texels, result.ao, plan, settings.texture_padding) if plan else ()
    return _Computed(scene, settings, radius, plan, vertices, samples, occlusion, result, images)


@dataclass(frozen=True)
class Baked:
    """AO computed for a scene, not written (``compute_ao``).

    scene:     the loaded ``Scene`` (its vertices, faces and parts).
    vertex_ao: (V,) float64 AO in [0, 1] per scene vertex (1: unused or no normal); None for a texture bake.
    images:    a texture bake's AO images, one per material group (``AoImage``: (H, W) float32 ``values``,
               (H, W) bool ``covered``), in the order of ``report.uv``; () for a vertex bake.
    report:    what the bake did (counts, timings, warnings); no outputs.
    """

    scene: Scene
    vertex_ao: np.ndarray | None
    images: tuple[AoImage, ...]
    report: BakeReport


@dataclass(frozen=True)
class _Computed:
    """Everything the stages made, for the writer and the report."""

    scene: Scene
    settings: BakeSettings
    radius: float
    plan: UvPlan | None
    vertices: Samples
    samples: Samples
    occlusion: object
    result: object
    images: tuple[AoImage, ...]

    @property
    def vertex_ao(self) -> np.ndarray | None:
        return None if self.plan else self.result.ao

    @property
    def vertex_normals(self) -> np.ndarray:
        return self.vertices.normals

    def report(self, written: Written, clock: Clock) -> BakeReport:
        return make_report(self.scene, self.samples, self.occlusion, self.result, written, self.settings,
                           self.radius, clock.times, self.plan)


def bake_settings(settings: BakeSettings | None = None, changes: dict | None = None) -> BakeSettings:
    """``settings`` (or ``DEFAULTS``) with ``changes`` by field name; a ``quality`` preset applies first."""
    changes = dict(changes or {})
    quality = changes.pop("quality", None)
    unknown = sorted(set(changes) - set(FIELDS))
    if unknown:
        raise SettingsError(f"unknown setting {unknown[0]!r}: pick one of {', '.join(FIELDS)} (or quality)")
    base = settings if settings is not None else DEFAULTS
    if quality is not None:
        base = settings_from_mapping({"quality": quality}, base=base)
    return base.replace(**changes) if changes else base


def resolve_radius(settings: BakeSettings, scene: Scene) -> float:
    """The AO radius in world units: ``radius``, or ``radius_fraction`` of the bbox diagonal."""
    return float(settings.radius) if settings.radius is not None else settings.radius_fraction * scene.diagonal
