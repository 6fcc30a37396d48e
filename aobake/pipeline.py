"""The whole bake, end to end: load -> [uv] -> samples -> [project] -> field -> ao -> write.

A vertex bake samples the vertices, and, on the parts whose vertex values are fitted by least squares
(``settings.vertex_fit``), points spread over their triangles too; a texture bake (``settings.texture``) first chooses or generates the
UV layout of each AO image, then samples its texels.  Neither computes what it won't write: a vertex bake
never unwraps, a texture bake never evaluates per-vertex AO.  The field comes after the samples because
values are computed only in the cells the samples' taps land in (design-notes.md, the band argument).
The backend (``settings.device``) builds the field and runs the estimator ``settings.method`` names.
A high-to-low bake (``high``) projects the low-poly samples onto the high-poly source first, and
evaluates AO there, against the high-poly field (per bake group with ``occlusion="group"``).

A least-squares vertex bake fits the vertex values to the AO over the surface last (``fit``).

``bake`` writes the result; ``compute_ao`` returns it as arrays (``Baked``) and writes nothing.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from aobake.backends import backend
from aobake.baked import Baked, Computed
from aobake.core import registry
from aobake.core.ahead import Ahead
from aobake.core.settings import BakeSettings, bake_settings, check_high_to_low, variant_choices
from aobake.estimators.base import wants
from aobake.estimators.stage import combined, evaluate
from aobake.io.files import check_folder, check_output
from aobake.io.load import load_scene
from aobake.io.scene import Scene
from aobake.output.extramaps import check_maps_output
from aobake.output.maps import check_plan
from aobake.projection.occluders import occluder_jobs
from aobake.projection.stage import HighSource, high_paths, load_sources, project_onto, vertex_directions
from aobake.report import BakeReport, Clock, Progress
from aobake.sampling.surface import surface_samples, with_surface
from aobake.sampling.mapimages import map_images
from aobake.sampling.texels import ao_images, texel_samples
from aobake.sampling.vertexfit import fit_vertices
from aobake.sampling.uv import plan_uvs
from aobake.sampling.vertices import vertex_samples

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
    check_maps_output(settings, output_path)
    check_output(Path(input_path), output_path, texture=settings.texture is not None, compress=settings.compress,
                 other_inputs=[*(high_paths(high) if high else ()), *([cage] if cage else ()),
                               *([settings.pack_into] if settings.pack_into else ())])
    if miss_map is not None:
        check_folder(Path(miss_map))
    clock = Clock(progress)
    with clock("load"):
        scene = load_scene(input_path, variant_choices(settings))
        # (the low-poly layout unwrapped in a forked child while the high-poly source loads: core.ahead)
        uvs = Ahead(plan_uvs, scene, settings) if high and settings.texture else None
        source, cage_scene = load_sources(scene, high, cage)
    baked = _compute(scene, settings, clock, source, cage_scene, output_path, uvs)
    with clock("write"):
        written = baked.write(output_path, miss_map)
    return baked.report(written, clock)


def compute_ao(source: str | Path | Scene, settings: BakeSettings | None = None, *, high=None,
               cage: str | Path | None = None, progress: Progress | None = None, **changes) -> Baked:
    """The AO of ``source`` (a file, or a loaded ``Scene``) as arrays; no file is read twice or written.
    ``high``, ``cage``: a high-to-low bake, as ``bake``'s."""
    settings = bake_settings(settings, changes)
    check_high_to_low(settings, high, cage)
    clock = Clock(progress)
    with clock("load"):
        scene = source if isinstance(source, Scene) else load_scene(source, variant_choices(settings))
        high_source, cage_scene = load_sources(scene, high, cage)
    return _compute(scene, settings, clock, high_source, cage_scene).baked(clock)


def _compute(scene: Scene, settings: BakeSettings, clock: Clock, high: HighSource | None = None,
             cage: Scene | None = None, output: Path | None = None, uvs: Ahead | None = None) -> Computed:
    radius = resolve_radius(settings, high.scene if high else scene)
    runner = backend(settings.device)
    estimator = runner.estimator(registry.METHODS[settings.method].estimator)
    plan = texels = projection = groups = surface = None
    if settings.texture:
        with clock("uv"):
            plan = uvs.result() if uvs is not None else plan_uvs(scene, settings)
            if output is not None:  # what the write stage could not do is refused now
                check_plan(scene, plan, settings, output)
    with clock("samples"):
        samples = vertices = vertex_samples(scene)
        if high:  # sampled along the projection normals: the low-poly ones, smoothed across hard edges
            samples = vertex_directions(scene, vertices)
        if plan:
            tangents = wants(settings, "bent-normal") and settings.normal_format != "object"
            texels = texel_samples(scene, plan, samples.normals, settings.supersample, tangents)
            samples = texels.samples
        else:  # the points over the triangles a least-squares fit reads (none with --vertex-fit point)
            surface = surface_samples(scene, samples, radius, settings.vertex_fit,
                                          registry.METHODS[settings.method].estimator)
    probes = with_surface(samples, surface)
    if high:
        with clock("project"):
            groups, projection = project_onto(scene, probes, high, cage, plan, settings, surface)
            probes = projection.samples
    occlusions, results = [], []
    for occluders, mine in occluder_jobs(scene, high, groups, probes, settings, radius):  # one, or one a group
        with clock("sdf"):
            occlusions.append(runner.build_field(occluders, mine, radius, settings))
        with clock("ao"):
            results.append((evaluate(estimator, occlusions[-1], mine, radius, settings), mine.active))
    with clock("ao"):
        result = combined(results)
        images = ao_images(texels, result.ao, plan, settings.texture_padding, runner.seam_solve) if plan else ()
        maps = map_images(texels, result, plan, settings) if plan else {}
    if surface is not None and len(surface.face):
        with clock("fit"):
            result = _fitted(scene, surface, samples, result, probes.active)
    least_squares = surface is not None and bool(surface.fitted.any())
    return Computed(scene, settings, radius, plan, vertices, samples, texels, occlusions, result, images,
                     high, groups, projection, runner.name, surface, maps, runner.on_cpu(settings, least_squares))


def _fitted(scene: Scene, surface, samples, result, active):
    """A least-squares vertex bake's per-vertex values: AO and thickness fitted over the surface
    (``sampling.vertexfit``), the bent normals the vertices' own (a direction is not fitted)."""
    fit = {"ao": fit_vertices(scene, surface, samples.normals, result.ao, active)}
    if result.thickness is not None:
        fit["thickness"] = fit_vertices(scene, surface, samples.normals, result.thickness, active)
    if result.bent is not None:
        fit["bent"] = result.bent[:len(samples.points)]
    return dataclasses.replace(result, **fit)


def resolve_radius(settings: BakeSettings, scene: Scene) -> float:
    """The AO radius in world units: ``radius``, or ``radius_fraction`` of the bbox diagonal."""
    return float(settings.radius) if settings.radius is not None else settings.radius_fraction * scene.diagonal
