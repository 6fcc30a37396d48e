"""What a bake made: ``Baked``, the arrays ``compute_ao`` returns, and ``Computed``, everything the
stages made, for the writer and the report."""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path

import numpy as np

from aobake.core.settings import BakeSettings
from aobake.estimators.base import AoResult
from aobake.estimators.thickness import thickness_distance
from aobake.io.files import Written
from aobake.io.scene import Scene
from aobake.output.maps import MAP_SUFFIXES, write_maps
from aobake.output.missmap import write_miss_map
from aobake.output.texture import write_texture_output
from aobake.output.usd import write_usd_output
from aobake.output.vertex import write_output
from aobake.io.usd import USD_SUFFIXES
from aobake.projection.groups import Groups
from aobake.projection.project import Projection
from aobake.projection.stage import HighSource, projection_warnings
from aobake.report import BakeReport, Clock, make_report
from aobake.sampling.surface import SurfaceSamples
from aobake.sampling.texels import AoImage, TexelSamples
from aobake.sampling.uv import UvPlan
from aobake.sampling.vertices import Samples


@dataclass(frozen=True)
class Baked:
    """AO computed for a scene, not written (``compute_ao``).

    scene:     the loaded ``Scene`` (its vertices, faces and parts).
    vertex_ao: (V,) float64 AO in [0, 1] per scene vertex (1: unused or no normal); None for a texture bake.
    images:    a texture bake's AO images, one per material group (``AoImage``: (H, W) float32 ``values``,
               (H, W) bool ``covered``), in the order of ``report.uv``; () for a vertex bake.
    report:    what the bake did (counts, timings, warnings); no outputs.
    plan:      a texture bake's UV layout (``UvPlan``: each image's group and each part's layout); None for a
               vertex bake.
    maps:      a texture bake's images of the maps beside AO (``--maps``), {name: one per group}
               (``sampling.mapimages``); {} for a vertex bake or AO alone.
    vertex_bent: (V, 3) world unit bent normals per vertex (a vertex bake with "bent-normal"), else None.
    vertex_thickness: (V,) thickness in [0, 1] per vertex (a vertex bake with "thickness"), else None.
    """

    scene: Scene
    vertex_ao: np.ndarray | None
    images: tuple[AoImage, ...]
    report: BakeReport
    plan: UvPlan | None = None
    maps: dict = dataclass_field(default_factory=dict)
    vertex_bent: np.ndarray | None = None
    vertex_thickness: np.ndarray | None = None


@dataclass(frozen=True)
class Computed:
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
    device: str = "cpu"  # the backend that built the field and ran the estimator
    surface: SurfaceSamples | None = None  # a vertex bake's surface samples and the parts fitted
    maps: dict = dataclass_field(default_factory=dict)  # a texture bake's images beside AO ({name: images})
    on_cpu: tuple = ()  # what of the bake ``device`` left to the CPU (``Backend.on_cpu``)

    @property
    def vertex_ao(self) -> np.ndarray | None:
        return None if self.plan else self.result.ao

    @property
    def vertex_bent(self) -> np.ndarray | None:
        return None if self.plan or self.result.bent is None else self.result.bent[:len(self.vertices.points)]

    @property
    def vertex_thickness(self) -> np.ndarray | None:
        return None if self.plan else self.result.thickness

    @property
    def vertex_normals(self) -> np.ndarray:
        return self.vertices.normals

    def write(self, output: Path, miss_map: Path | None = None) -> Written:
        """The write stage: AO textures or vertex AO into ``output``, and the projection's miss map."""
        distance = thickness_distance(self.settings, self.radius)
        if Path(output).suffix.lower() in USD_SUFFIXES:
            written = write_usd_output(self.scene, output, self.settings, ao=self.vertex_ao, bent=self.vertex_bent,
                                       thickness=self.vertex_thickness, plan=self.plan, images=self.images,
                                       maps=self.maps, distance=distance)
        elif self.plan and Path(output).suffix.lower() in MAP_SUFFIXES:
            written = write_maps(self.scene, self.plan, self.images, output, self.settings, self.vertex_normals,
                                 self.maps, distance)
        elif self.plan:
            written = write_texture_output(self.scene, self.plan, self.images, output, self.settings,
                                           self.vertex_normals, self.maps, distance)
        else:
            written = write_output(self.scene, self.vertex_ao, output, self.settings, self.vertex_normals,
                                   self.vertex_bent, self.vertex_thickness)
        if miss_map is not None:
            written = written.plus(write_miss_map(miss_map, self.texels, self.projection, self.plan,
                                                  protected=[self.scene.source, *written.files]))
        return written

    def baked(self, clock: Clock) -> Baked:
        """What ``compute_ao`` returns: the arrays and the report, nothing written."""
        return Baked(self.scene, self.vertex_ao, self.images, self.report(Written((), (), ()), clock), self.plan,
                     self.maps, self.vertex_bent, self.vertex_thickness)

    def report(self, written: Written, clock: Clock) -> BakeReport:
        extra, notes = {"device": self.device, **fit_counts(self.scene, self.surface, self.settings)}, []
        if self.on_cpu:
            extra["on_cpu"] = list(self.on_cpu)
        if self.high is not None:
            extra |= {"high_triangles": int(len(self.high.scene.faces)), "bake_groups": len(self.groups.names),
                     **self.projection.counts()}
            notes = projection_warnings(self.scene, self.high, self.groups, self.projection)
        return make_report(self.scene, self.samples, self.occlusions, self.result, written, self.settings,
                           self.radius, clock.times, self.plan, extra, notes)


def fit_counts(scene: Scene, surface: SurfaceSamples | None, settings: BakeSettings) -> dict:
    """What a vertex bake's fit did, for the report: which fit ran ("point", "least-squares", or "mixed"),
    on which parts, and on how many surface samples; nothing for a texture bake."""
    if surface is None:
        return {}
    fits = ["least-squares" if f else "point" for f in surface.fitted]
    overall = fits[0] if len(set(fits)) == 1 else "mixed" if fits else "point"
    return {"vertex_fit": overall, "vertex_fit_setting": settings.vertex_fit, "vertex_fit_parts": fits,
            "least_squares_parts": int(surface.fitted.sum()), "surface_samples": int(len(surface.face))}
