"""The SDF stage: what occludes ``scene``, how its parts bound space, and the field for the samples.

The field is the one ``settings.method`` names (``registry.METHODS`` -> ``registry.FIELDS``), built over
the exact SDF of the occluders.  A field exact at every tap (``exact_at_taps``) is used as it is; a grid,
which interpolates, also gets cells for the taps of normals turned after it was built, and a check of
the taps it reads on the wrong side of walls thinner than a cell.
"""

from __future__ import annotations

import numpy as np

from aobake.analysis.normals import turn_inward_normals, turned
from aobake.analysis.shells import Shells, classify_parts, two_sided_samples
from aobake.core import registry
from aobake.fields.exact import ExactSdf
from aobake.fields.grid import thin_wall_share
from aobake.fields.occlusion import Occlusion
from aobake.geometry.taps import pattern_heights


def exact_sdf(scene, settings, shells: Shells, closest=None, winding=None) -> ExactSdf:
    """The exact SDF of the occluders, signed by the winding number of all but rooms and sheets (``closest``,
    ``winding``: ``ExactSdf``'s)."""
    return ExactSdf(scene.vertices, scene.occluder_faces(settings.blend_occludes),
                    scene.occluder_faces(settings.blend_occludes, exclude=shells.rooms + shells.sheets),
                    band=registry.METHODS[settings.method].field in ("auto", "grid"), closest=closest,
                    winding=winding)


def build_field(scene, samples, radius: float, settings, exact: "ExactSdf | None" = None,
                closest=None, winding=None) -> Occlusion:
    """The occluders of ``scene`` and the field for ``samples``, with the probe normals (inside-out solids
    and inward vertex normals turned outward).

    ``exact``: reuse an exact SDF already built for the same scene and settings; ``closest``, ``winding``:
    what builds the band's closest-point search and the winding number's (``ExactSdf``'s).
    """
    occluders = scene.occluder_faces(settings.blend_occludes)
    shells = classify_parts(scene, settings)
    back = two_sided_samples(scene, samples, shells.sheets, settings.two_sided)
    normals = samples.normals  # copied only where some are turned
    if shells.inverted and samples.part is not None:
        normals = turned(normals, np.flatnonzero(np.isin(samples.part, shells.inverted)))
    common = dict(vertices=scene.vertices, rooms=shells.rooms, sheets=shells.sheets, back=back, normals=normals,
                  inverted=shells.inverted)
    kind = registry.METHODS[settings.method].field
    if kind is None:  # the estimator reads the triangles alone
        return Occlusion(occluders, None, None, **common)
    exact = exact if exact is not None else exact_sdf(scene, settings, shells, closest, winding)
    if not samples.active.any():
        kind = "exact"  # nothing to build a grid over
    on = samples.active
    if on.all() and not len(back):  # (no copies of millions of rows)
        points, probe = samples.points, normals
    else:
        points = np.concatenate([samples.points[on], samples.points[back]])
        probe = np.concatenate([normals[on], -normals[back]])
    field = registry.load(registry.FIELDS, kind)(exact, points, probe, radius, settings)
    heights = pattern_heights(radius, settings)
    flipped = turn_inward_normals(field, exact, scene, samples, normals, float(heights[0]))
    if len(flipped):
        aliased = probe is normals
        normals = turned(normals, flipped)
        probe = normals if aliased else probe
    common.update(flipped=len(flipped), normals=normals)
    if field.exact_at_taps:
        return Occlusion(occluders, exact, field, **common)
    if len(flipped):  # their taps get cells of their own
        field = field.extended(exact, samples.points[flipped], normals[flipped], radius, settings)
    thin = thin_wall_share(exact, field, points, probe, heights)  # (along the normal: the pattern's first)
    common["thin_taps"] = int(round(thin * len(points) * len(heights)))
    return Occlusion(occluders, exact, field, thin=thin, **common)
