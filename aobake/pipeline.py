"""The whole bake, end to end: load -> [uv] -> samples -> [project] -> field -> ao -> write.

A vertex bake samples the vertices; a texture bake (``settings.texture``) first chooses or generates the
UV layout of each AO image, then samples its texels.  Neither computes what it won't write: a vertex bake
never unwraps, a texture bake never evaluates per-vertex AO.  The field comes after the samples because
values are computed only in the cells the samples' taps land in (design-notes.md, the band argument).
The backend (``settings.backend``) builds the field and runs the estimator ``settings.method`` names.
A high-to-low bake (``high``) projects the low-poly samples onto the high-poly source first, and
evaluates AO there, against the high-poly field (per bake group with ``occlusion="group"``).

``bake`` writes the result; ``compute_ao`` returns it as arrays (``Baked``) and writes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aobake.backends import backend
from aobake.core import registry
from aobake.core.errors import SettingsError
from aobake.core.settings import DEFAULTS, FIELDS, HIGH_TO_LOW, BakeSettings, settings_from_mapping
from aobake.estimators.base import AoResult, combined, evaluate
from aobake.io.files import Written, check_folder, check_output
from aobake.io.load import load_scene
from aobake.io.scene import Scene
from aobake.output.missmap import write_miss_map
from aobake.output.texture import write_texture_output
from aobake.output.vertex import write_output
from aobake.projection.groups import Groups
from aobake.projection.occluders import occluder_jobs
from aobake.projection.project import Projection
from aobake.projection.stage import (HighSource, groups_of, load_cage, load_high, project_samples, projection_warnings,
                                     vertex_directions)
from aobake.report import BakeReport, Clock, Progress, make_report
from aobake.sampling.texels import AoImage, TexelSamples, ao_images, texel_samples
from aobake.sampling.uv import UvPlan, plan_uvs
from aobake.sampling.vertices import Samples, vertex_samples

__all__ = ["Baked", "BakeReport", "bake", "compute_ao", "resolve_radius"]


def bake(input_path: str | Path, output_path: str | Path, settings: BakeSettings | None = None, *,
         high=None, cage: str | Path | None = None, miss_map: str | Path | None = None,
         progress: Progress | None = None, **changes) -> BakeReport:
    """Bake AO of ``input_path`` into ``output_path``: per vertex, or textures with ``texture=SIZE``.

    ``settings`` (default ``DEFAULTS``), then ``changes`` by field name (``quality="high"`` picks a preset
    first), e.g. ``bake("crate.glb", "crate_ao.glb", texture=1024)``.  ``high``: bake the AO of this
    high-poly source (a file, several, or a folder of parts) onto ``input_path``, projected along its
    normals or from ``cage``; ``miss_map``: a PNG of where that projection missed (texture bakes).
    """
    settings = bake_settings(settings, changes)
    check_high_to_low(settings, high, cage, miss_map)
    output_path = Path(output_path)
    check_output(Path(input_path), output_path, texture=settings.texture is not None)
    if miss_map is not None:
        check_folder(Path(miss_map))
    clock = Clock(progress or (lambda stage, message: None))
    with clock("load"):
        scene = load_scene(input_path)
        source, cage_scene = _sources(scene, high, cage)
    baked = _compute(scene, settings, clock, source, cage_scene)
    with clock("write"):
        if baked.plan:
            written = write_texture_output(scene, baked.plan, baked.images, output_path, settings,
                                           baked.vertex_normals)
        else:
            written = write_output(scene, baked.vertex_ao, output_path, settings, baked.vertex_normals)
        if miss_map is not None:
            written = written.plus(write_miss_map(miss_map, baked.texels, baked.projection, baked.plan,
                                                  protected=[scene.source, *written.files]))
    return baked.report(written, clock)


def compute_ao(source: str | Path | Scene, settings: BakeSettings | None = None, *, high=None,
               cage: str | Path | None = None, progress: Progress | None = None, **changes) -> "Baked":
    """The AO of ``source`` (a file, or a loaded ``Scene``) as arrays; no file is read twice or written.
    ``high``, ``cage``: a high-to-low bake, as ``bake``'s."""
    settings = bake_settings(settings, changes)
    check_high_to_low(settings, high, cage)
    clock = Clock(progress or (lambda stage, message: None))
    with clock("load"):
        scene = source if isinstance(source, Scene) else load_scene(source)
        high_source, cage_scene = _sources(scene, high, cage)
    baked = _compute(scene, settings, clock, high_source, cage_scene)
    return Baked(scene, baked.vertex_ao, baked.images, baked.report(Written((), (), ()), clock))


def _compute(scene: Scene, settings: BakeSettings, clock: Clock, high: HighSource | None = None,
             cage: Scene | None = None) -> "_Computed":
    radius = resolve_radius(settings, high.scene if high else scene)
    runner = backend(settings.backend)
    estimator = runner.estimator(registry.METHODS[settings.method].estimator)
    plan = texels = projection = groups = None
    if settings.texture:
        with clock("uv"):
            plan = plan_uvs(scene, settings)
    with clock("samples"):
        samples = vertices = vertex_samples(scene)
        if high:  # sampled along the projection normals: the low-poly ones, smoothed across hard edges
            samples = vertex_directions(scene, vertices)
        if plan:
            texels = texel_samples(scene, plan, samples.normals, settings.supersample)
            samples = texels.samples
    probes = samples
    if high:
        with clock("project"):
            groups = groups_of(scene, high, settings)
            at_cage = cage_points(cage, plan, settings) if cage else None
            projection = project_samples(scene, samples, high, groups, settings, at_cage)
            probes = projection.samples
    occlusions, results = [], []
    for occluders, mine in occluder_jobs(scene, high, groups, probes, settings, radius):  # one, or one a group
        with clock("sdf"):
            occlusions.append(runner.build_field(occluders, mine, radius, settings))
        with clock("ao"):
            results.append((evaluate(estimator, occlusions[-1], mine, radius, settings), mine.active))
    with clock("ao"):
        result = combined(results)
        images = ao_images(texels, result.ao, plan, settings.texture_padding) if plan else ()
    return _Computed(scene, settings, radius, plan, vertices, samples, texels, occlusions, result, images,
                     high, groups, projection)


def _sources(scene: Scene, high, cage) -> tuple[HighSource | None, Scene | None]:
    """The high-poly source and the cage of a high-to-low bake (None, None for a self-bake)."""
    if not high:
        return None, None
    return load_high(high), (load_cage(cage, scene) if cage else None)


def cage_points(cage: Scene, plan: UvPlan | None, settings) -> np.ndarray:
    """Each sample's point on the cage: the cage's vertices, or its surface at the same texels."""
    if plan is None:
        return cage.vertices
    return texel_samples(cage, plan, np.zeros_like(cage.vertices), settings.supersample).samples.points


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
    texels: TexelSamples | None
    occlusions: list
    result: AoResult
    images: tuple[AoImage, ...]
    high: HighSource | None = None
    groups: Groups | None = None
    projection: Projection | None = None

    @property
    def vertex_ao(self) -> np.ndarray | None:
        return None if self.plan else self.result.ao

    @property
    def vertex_normals(self) -> np.ndarray:
        return self.vertices.normals

    def report(self, written: Written, clock: Clock) -> BakeReport:
        extra, notes = {}, []
        if self.high is not None:
            extra = {"high_triangles": int(len(self.high.scene.faces)), "bake_groups": len(self.groups.names),
                     **self.projection.counts()}
            notes = projection_warnings(self.scene, self.high, self.groups, self.projection)
        return make_report(self.scene, self.samples, self.occlusions, self.result, written, self.settings,
                           self.radius, clock.times, self.plan, extra, notes)


def check_high_to_low(settings: BakeSettings, high, cage=None, miss_map=None) -> None:
    """Refuse high-to-low settings and files without ``high`` (``SettingsError`` naming them)."""
    if high:
        if miss_map is not None and not settings.texture:
            raise SettingsError("--miss-map draws a texture bake's projection: add --texture SIZE, or drop it")
        return
    given = [name for name in HIGH_TO_LOW if getattr(settings, name) != getattr(DEFAULTS, name)]
    given += [flag for flag, value in (("cage", cage), ("miss_map", miss_map)) if value is not None]
    if given:
        raise SettingsError(f"--{given[0].replace('_', '-')} is for high-to-low bakes: add --high HIGH, or drop it")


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
