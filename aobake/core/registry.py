"""Where each plug-in lives: a new field, estimator or backend is one module and one line here.

Entries are ``"module:attribute"`` strings, imported on first use (``load``): this table sits at the
bottom of the house, so ``settings`` can validate names against it without importing what they name.

- ``FIELDS``: builders ``build(exact, points, normals, radius, settings) -> Field`` (``aobake.fields``).
- ``ESTIMATORS``: classes whose instances are ``Estimator``s (``aobake.estimators``).
- ``BACKENDS``: classes whose instances are ``Backend``s (``aobake.backends``).
- ``CODECS``: modules (``decode(doc)``, ``encode(doc)``) of the glTF extensions that compress geometry, by
  extension name (``aobake.io.compression``); ``COMPRESSION``: the ``--compress`` names of the same modules.
- ``METHODS``: what ``--method`` names: an estimator, and the field it reads (None: it reads none).
"""

from __future__ import annotations

import importlib
from typing import NamedTuple

FIELDS = {
    "auto": "aobake.fields.grid:auto_field",     # the grid, or the exact SDF at the taps where they are fewer
    "grid": "aobake.fields.grid:grid_field",     # the sparse trilinear grid over the taps' cells
    "exact": "aobake.fields.exact:exact_field",  # the exact SDF at every tap (the grid's reference)
}

ESTIMATORS = {
    "calcao": "aobake.estimators.calcao:CalcAo",         # calcAO through a field (calcao.md)
    "raytrace": "aobake.estimators.raytrace:RayTraced",  # Embree hemisphere visibility (calcAO's reference)
    "cones": "aobake.estimators.cones:Cones",             # cones traced through a field (ray tracing's look)
}

BACKENDS = {
    "cpu": "aobake.backends.cpu:CpuBackend",
    "cuda": "aobake.backends.cuda:CudaBackend",  # CuPy on an NVIDIA GPU (extra aobake[cuda])
}


CODECS = {
    "KHR_draco_mesh_compression": "aobake.io.draco",  # Draco meshes, through DracoPy
    "EXT_meshopt_compression": "aobake.io.meshopt",   # meshoptimizer's codec, through the meshopt binding
    "KHR_meshopt_compression": "aobake.io.meshopt",
}
COMPRESSION = {"draco": "aobake.io.draco", "meshopt": "aobake.io.meshopt"}


class Method(NamedTuple):
    estimator: str
    field: str | None


METHODS = {
    "auto": Method("calcao", "auto"),
    "grid": Method("calcao", "grid"),
    "exact": Method("calcao", "exact"),
    "raytrace": Method("raytrace", None),
    "cones": Method("cones", "auto"),
}


def load(table: dict[str, str], name: str):
    """The object ``table[name]`` names, imported (a module where the entry names no attribute)."""
    module, _, attribute = table[name].partition(":")
    loaded = importlib.import_module(module)
    return getattr(loaded, attribute) if attribute else loaded
