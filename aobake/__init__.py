"""aobake: bake ambient occlusion (calcAO over a sparse SDF grid) into game assets."""

__version__ = "0.1.0"

from .errors import AobakeError  # noqa: E402
from .settings import DEFAULTS, BakeSettings  # noqa: E402


def bake(*args, **kwargs):
    """See :func:`aobake.pipeline.bake`."""
    from .pipeline import bake as _bake

    return _bake(*args, **kwargs)


__all__ = ["AobakeError", "BakeSettings", "DEFAULTS", "bake", "__version__"]
