"""What occludes a bake, and the field its estimator reads: the SDF stage's output (``Occlusion``)."""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field
from functools import cached_property

import numpy as np

from aobake.geometry.rays import embree_scene

THIN_WALL_WARNING = 0.01  # share of checked taps on the wrong side of a thin wall that earns a warning


@dataclass(frozen=True)
class Occlusion:
    """What occludes, and the field calcAO reads (stage 3's output).

    occluders: (F, 3) faces that cast occlusion (alpha-blended ones dropped unless asked for).
    vertices:  (V, 3) world positions ``occluders`` index (the scene's).
    exact:     the exact SDF (None for estimators that read no field: "raytrace").
    field:     what the estimator reads (a ``Field``: ``exact``, a sparse ``SdfGrid`` over it, ...).
    rooms:     parts taken as rooms (inside-out shells around geometry).
    thin:      share of checked taps the grid reads on the wrong side of a thin wall.
    sheets:    parts that are open sheets: unsigned (they bound no inside).
    back:      (B,) int64 samples also evaluated from their back side (two-sided sheets).
    normals:   (N, 3) the probe normals calcAO follows (None: the samples' own).
    inverted:  inside-out solids (closed, empty, wound backwards): their samples probe outward.
    flipped:   samples whose normal pointed into a solid and was turned.
    tracer:    what finds and ray traces the samples the field can't see (``estimators.stage``): None, the
               CPU's (Embree); a backend's own (the CUDA backend's, on the GPU).
    """

    occluders: np.ndarray
    exact: object
    field: object
    vertices: np.ndarray | None = None
    rooms: tuple[int, ...] = ()
    thin: float = 0.0
    sheets: tuple[int, ...] = ()
    back: np.ndarray = dataclass_field(default_factory=lambda: np.zeros(0, np.int64))
    normals: np.ndarray | None = None
    inverted: tuple[int, ...] = ()
    flipped: int = 0
    thin_taps: int = 0  # the bake's taps estimated to read the wrong side of a thin wall (thin x all taps)
    tracer: object = None

    @cached_property
    def rays(self):
        """The occluders' Embree scene, ``geometry.rays.embree_scene`` (scene, centre): built on first use, and
        shared by whatever traces rays against them (the hidden samples, a fit to rays)."""
        return embree_scene(self.vertices, self.occluders)

    def counts(self) -> dict:
        out = {} if self.exact is None else {"exact_sdf_queries": int(self.exact.queries)}
        if self.field is not None:
            out.update(self.field.counts())
        out.update(two_sided_samples=int(len(self.back)), normals_turned=int(self.flipped))
        return out

    def warnings(self, scene, settings) -> list[str]:
        out = [f"{scene.parts[i].name}: a closed shell wound inside-out (its normals point into it): taken as a "
               f"room, empty inside (--inverted solid keeps it solid)" for i in self.rooms]
        out += [f"{scene.parts[i].name}: a closed solid wound inside-out (its normals point into it): probed "
                f"outward" for i in self.inverted]
        if self.flipped:
            out.append(f"{self.flipped} vertex or texel normals pointed into a solid (inconsistent winding or "
                       f"flipped normals): probed outward")
        if self.thin > THIN_WALL_WARNING:
            out.append(f"about {self.thin_taps:,} taps ({100 * self.thin:.1f}% of those checked) read the wrong side "
                       f"of walls thinner than a grid cell (or of open sheets) ({self.field.cell:.3g}): --cell-ratio "
                       f"{settings.cell_ratio / 2:.3g}, --quality high or --method exact resolves them")
        return out
