"""The whole bake, end to end: load -> [uv] -> samples -> sdf -> ao -> write.

A vertex bake samples the vertices; a texture bake (``settings.texture``)
first chooses or generates the UV layout of each AO image, then samples its
texels.  Neither computes what it won't write: a vertex bake never unwraps,
a texture bake never evaluates per-vertex AO.  The SDF stage comes after the
samples because it computes values only in the cells the samples' taps land
in (design-notes.md, the band argument).
"""

from __future__ import annotations

from pathlib import Path

from .ao import evaluate_ao
from .load import Scene, load_scene
from .report import BakeReport, Clock, Progress, make_report
from .samples import vertex_samples
from .sdf import build_field
from .settings import DEFAULTS, BakeSettings
from .texels import ao_images, texel_samples
from .uv import plan_uvs
from .write import check_output, write_output
from .write_texture import write_texture_output

__all__ = ["BakeReport", "bake", "resolve_radius"]


def bake(input_path: str | Path, output_path: str | Path, settings: BakeSettings = DEFAULTS,
         progress: Progress | None = None) -> BakeReport:
    """Bake AO of ``input_path`` into ``output_path``: per vertex, or textures with ``settings.texture``."""
    clock = Clock(progress or (lambda stage, message: None))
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
        occlusion = build_field(scene, samples, radius, settings)
    with clock("ao"):
        result = evaluate_ao(occlusion, scene, samples, radius, settings)
    with clock("write"):
        if plan:
            images = ao_images(texels, result.ao, plan, settings.texture_padding)
            written = write_texture_output(scene, plan, images, output_path, settings, vertices.normals)
        else:
            written = write_output(scene, result.ao, output_path, settings, samples.normals)
    return make_report(scene, samples, occlusion, result, written, settings, radius, clock.times, plan)


def resolve_radius(settings: BakeSettings, scene: Scene) -> float:
    """The AO radius in world units: ``radius``, or ``radius_fraction`` of the bbox diagonal."""
    return float(settings.radius) if settings.radius is not None else settings.radius_fraction * scene.diagonal
