"""aobake: bake ambient occlusion (calcAO over a sparse SDF grid) into game assets.

The Python API (docs/api.md)::

    import aobake

    report = aobake.bake("crate.glb", "crate_ao.glb", texture=1024)   # writes crate_ao.glb
    baked = aobake.compute_ao("crate.glb")                            # writes nothing
    baked.vertex_ao                                                   # (V,) AO per scene vertex
"""

from aobake.core.errors import AobakeError
from aobake.core.settings import DEFAULTS, BakeSettings
from aobake.core.version import __version__


def bake(input_path, output_path, settings=None, *, progress=None, **changes):
    """Bake AO of ``input_path`` into ``output_path``; returns the ``BakeReport`` (``aobake.pipeline.bake``)."""
    from aobake.pipeline import bake as _bake

    return _bake(input_path, output_path, settings, progress=progress, **changes)


def compute_ao(source, settings=None, *, progress=None, **changes):
    """The AO of ``source`` as arrays, writing nothing (``aobake.pipeline.compute_ao``)."""
    from aobake.pipeline import compute_ao as _compute_ao

    return _compute_ao(source, settings, progress=progress, **changes)


__all__ = ["AobakeError", "BakeSettings", "DEFAULTS", "bake", "compute_ao", "__version__"]
