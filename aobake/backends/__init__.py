"""Backends: where a bake's field is built and its estimator runs (``registry.BACKENDS``).

A backend (``Backend``) builds the SDF stage's ``Occlusion`` and hands out estimators by name.  The CPU
backend (``cpu.py``) is the reference; another one (CUDA) is one more module and one registry line, and
says why it can't run on a machine (``unavailable``) instead of failing halfway through a bake.
"""

from __future__ import annotations

from typing import Protocol

from aobake.core import registry
from aobake.core.errors import SettingsError


class Backend(Protocol):
    name: str
    seam_solve: object  # what solves the seams' stitch (``sampling.seams.stitched``'s ``solve``; None: scipy)

    def unavailable(self) -> str | None:
        """Why this backend can't run here (a missing driver or package), or None."""

    def build_field(self, scene, samples, radius: float, settings):
        """The SDF stage: what occludes ``scene`` and the field for ``samples`` (an ``Occlusion``)."""

    def estimator(self, name: str):
        """The ``Estimator`` registered as ``name`` (registry.ESTIMATORS)."""

    def on_cpu(self, settings, least_squares: bool) -> tuple[str, ...]:
        """What of a bake with ``settings`` (``least_squares``: a vertex bake fitted over its surface) this
        backend leaves to the CPU's code, in words, for the report (none for the CPU backend itself)."""


def backend(name: str) -> Backend:
    """The backend ``name`` (a ``--device``: "auto" is CUDA where it can run, else the CPU), ready to run
    (``SettingsError`` naming the reason where it can't)."""
    if name == "auto":
        cuda = registry.load(registry.BACKENDS, "cuda")()
        return cuda if cuda.unavailable() is None else registry.load(registry.BACKENDS, "cpu")()
    chosen = registry.load(registry.BACKENDS, name)()
    reason = chosen.unavailable()
    if reason:
        raise SettingsError(f"--device {name} can't run here: {reason}")
    return chosen


def estimator_for(settings):
    """The estimator ``settings.method`` names, from ``settings.device``'s backend."""
    return backend(settings.device).estimator(registry.METHODS[settings.method].estimator)
