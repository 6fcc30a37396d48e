"""The CPU backend: numpy, numba kernels, libigl, fcpw and Embree (the reference every backend matches)."""

from __future__ import annotations

from aobake.core import registry
from aobake.fields.build import build_field


class CpuBackend:
    name = "cpu"
    seam_solve = None  # the stitch's own (scipy)

    def unavailable(self) -> str | None:
        return None

    def build_field(self, scene, samples, radius: float, settings):
        return build_field(scene, samples, radius, settings)

    def estimator(self, name: str):
        return registry.load(registry.ESTIMATORS, name)()

    def on_cpu(self, settings, least_squares: bool) -> tuple[str, ...]:
        return ()
