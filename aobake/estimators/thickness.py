"""Thickness (``--maps thickness``): how far the inside reaches behind each sample; the ray version (Embree, the
reference) here, the field version in ``estimators.field_thickness``, and the choice (``bake_thickness``).

What Substance's "Thickness Map from Mesh" measures: from a point p with unit normal n, ``rays`` directions
are drawn from the cosine-weighted lobe about the inward normal -n, each ray is cast into the inside, and the
distance to its first hit is averaged, each distance clamped to the thickness distance D (``--thickness-
distance``, by default the AO radius).  thickness = mean(min(t, D)) / D in [0, 1]: white = D thick or more.

- A ray that meets nothing within D counts D (the part is that thick there).
- **Open meshes and sheets**: a ray that meets nothing at *any* distance has left through an opening (or off
  a sheet, which bounds no inside): it measured no inside and counts 0.  So a lone sheet (a card, a leaf,
  the alligator) is 0 thick, and an open shell (a teapot's lid rim) reads as thin as the share of its
  inward rays that escape; a closed solid is what its walls say.
- A sphere of radius r: the chord along a ray at angle theta to -n is 2 r cos(theta), whose cosine-weighted
  mean is 4r/3 (with D >= 2r); a slab of thickness t: t / cos(theta), clamped to D (tests/test_maps.py).

The rays start just inside the surface (``OFFSET`` of D), and are drawn from a hash of the sample's key
(``raytrace.point_keys``: its cell in the asset's frame): the copies of a vertex split at a seam get the
same value, and the asset the same rays wherever it stands.
By default 16 stratified rays a texel and 64 a vertex (``THICKNESS_RAYS``); ``--method raytrace``'s
``--rays`` with that method (the reference).

Which one a bake uses (``--thickness-method``, setting ``thickness_method``): "auto" reads the field where
the bake's estimator has one (calcAO, the cones) and the occluders are one closed solid (``one_solid``:
spot, fandisk, the Duck, a closed scan), and traces rays elsewhere: with ``--method raytrace``, and on open
meshes, sheets and scenes of several parts, where the field's inside (the union of the parts, across
their openings' winding numbers) is not the rays' (which stop at the first face of the part a ray enters:
the truck's interpenetrating parts read 0.08 thicker from the field, 0.097 from the 1024-ray reference
against the rays' 0.011; benchmarks/maps.py); "field" and "rays" choose.  With the field, the samples the
field can't see (``stage``'s hidden samples, ray traced for their AO) get ray traced thickness too.
"""

from __future__ import annotations

import numpy as np

from aobake.core import registry
from aobake.fields.crossings import closed_shell
from aobake.estimators.field_thickness import TEXEL_DIRECTIONS, VERTEX_DIRECTIONS, field_thickness
from aobake.estimators.raytrace import CHUNK_RAYS, cosine_directions, point_keys, point_uniforms
from aobake.geometry.rays import NEAR, OFFSET, embree_scene, first_hits
from aobake.sampling.vertices import groups_of_equal_rows

TEXEL_THICKNESS_RAYS = 16   # per texel (each texel's rays differ; the map averages neighbours)
VERTEX_THICKNESS_RAYS = 64  # per vertex: few samples, each shown


def bake_thickness(occlusion, samples, normals: np.ndarray, radius: float, settings,
                   hidden: np.ndarray) -> np.ndarray:
    """(N,) thickness of a bake's ``samples`` about the probe ``normals``: from the field or by rays, as
    ``settings`` choose (``uses_field``), the ``hidden`` samples (rows the field can't see) by rays."""
    distance = thickness_distance(settings, radius)
    rays = thickness_rays(settings)
    if not uses_field(settings, occlusion) or occlusion.exact is None:
        return raytrace_thickness(occlusion.vertices, occlusion.occluders, samples.points, normals, distance, rays,
                                  samples.active, built=occlusion.rays)
    seen = samples.active.copy()
    seen[hidden] = False
    directions = TEXEL_DIRECTIONS if settings.texture else VERTEX_DIRECTIONS
    out, _ = field_thickness(occlusion.exact, occlusion.field, samples.points, normals, distance, radius,
                             settings.cell_ratio, directions, active=seen)
    if len(hidden):
        out[hidden] = raytrace_thickness(occlusion.vertices, occlusion.occluders, samples.points[hidden],
                                         normals[hidden], distance, rays, built=occlusion.rays,
                                         keys=point_keys(samples.points[hidden], occlusion.vertices))
    return out


def uses_field(settings, occlusion) -> bool:
    """Whether a bake's thickness is read from the field: ``thickness_method`` "field", or "auto" with an
    estimator that reads one, over one closed solid (``one_solid``)."""
    if settings.thickness_method == "auto":
        return registry.METHODS[settings.method].field is not None and one_solid(occlusion)
    return settings.thickness_method == "field"


def one_solid(occlusion) -> bool:
    """Whether the occluders are one closed solid: one closed manifold shell once vertices at the same
    position are one (``fields.crossings.closed_shell``; UV seams split a mesh's vertices, not its surface)."""
    faces = occlusion.occluders
    if occlusion.vertices is None or not len(faces):
        return False
    group = groups_of_equal_rows(occlusion.vertices)
    return closed_shell(group[faces], int(group.max()) + 1)


def thickness_rays(settings) -> int:
    """The rays per sample of a bake's thickness: ``--rays`` with ``--method raytrace``, else 16 a texel and
    64 a vertex."""
    if settings.method == "raytrace":
        return settings.rays
    return TEXEL_THICKNESS_RAYS if settings.texture else VERTEX_THICKNESS_RAYS


def thickness_distance(settings, radius: float) -> float:
    """The thickness distance D in world units: ``--thickness-distance``, else the AO radius."""
    return float(settings.thickness_distance) if settings.thickness_distance is not None else float(radius)


def raytrace_thickness(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray,
                       distance: float, rays: int = 64, active: np.ndarray | None = None, built=None,
                       seed: int = 7, keys: np.ndarray | None = None) -> np.ndarray:
    """(N,) thickness in [0, 1] at ``points`` with unit outward ``normals`` against the triangles (vertices,
    faces): the mean first-hit distance over ``rays`` cosine-distributed rays about -normal, each clamped to
    ``distance``, over ``distance``; rays that meet nothing at all count 0 (an opening).  Inactive samples
    get 0.  ``built``: the triangles' ``embree_scene`` if the caller has it; ``keys``: what each sample's
    rays are drawn from (``raytrace.point_keys``; default the points' own, in the frame of ``vertices``)."""
    scene, center = built if built is not None else embree_scene(vertices, faces)
    out = np.zeros(len(points))
    on = np.flatnonzero(np.ones(len(points), bool) if active is None else active)
    if not len(faces) or not len(on):
        return out
    if keys is None:
        keys = np.zeros(len(points), np.int64)
        keys[on] = point_keys(points[on], vertices)
    chunk = max(1, CHUNK_RAYS // rays)
    for start in range(0, len(on), chunk):
        idx = on[start:start + chunk]
        inward = -np.asarray(normals[idx], np.float64)
        uniforms = point_uniforms(keys[idx], rays, seed)
        dirs = cosine_directions(inward, rays, np.random.default_rng(seed), np.float32, uniforms).reshape(-1, 3)
        origins = np.repeat(scene.local(points[idx] - center + inward * (OFFSET * distance)), rays, axis=0)
        origins += dirs * np.float32(NEAR * distance / scene.unit)
        _, _, reach = first_hits(scene, origins, dirs, local=True)  # (inf where it meets nothing at all)
        reach = np.where(np.isfinite(reach), np.minimum(reach, distance), 0.0)
        out[idx] = reach.reshape(-1, rays).mean(axis=1) / distance
    return out

