"""Samples hidden from a distance field: inside a solid, or under a surface nearer than the field's first read.

A field is read at taps off the surface (calcAO's first at R/13, the cones' first step too), so what lies
nearer than that is past it: a vertex or texel inside another part (a part sunk into another, a texel on
a chart's rim whose nearest point lies inside the neighbouring part) or under a layer a hair above it (a
decal, a trim panel).  One ray along each sample's normal, from just off the surface as the ray tracer's
rays start, finds them: it meets a back face (the sample is inside a solid) or a face nearer than the first
read.  The AO stage ray traces these for every estimator that reads a field (``estimators.stage``);
``docs/accuracy.md`` ("Chart rims") has what they cost and change.  Faces coincident with the sample's own
(a box resting exactly on a floor) may be met first and hide the case.  A sample on a crease whose normal
runs along the other face (the foot of a wall) may be taken as hidden too (the ray meets the wall's top from
inside): it then gets the ray tracer's answer there (0.5 at a wall's foot, where calcAO reads 0.09), which is
the better one (excluding such grazing rays raised the truck's per-vertex error: cones 0.0423 -> 0.0435).
"""

from __future__ import annotations

import numpy as np

from aobake.geometry.rays import OFFSET, in_threads


def hidden_samples(built, vertices, faces, points, normals, active, radius: float, first: float) -> np.ndarray:
    """(H,) int64: the active samples whose normal ray (from ``OFFSET`` R off the surface, as the ray
    tracer's) meets a back face, or any face nearer than ``first``, the field's first read; ``built``: the
    ``embree_scene`` (scene, centre) of the occluders (``vertices``, ``faces``).  The rays run on every core
    (``rays.in_threads``)."""
    rows = np.flatnonzero(active)
    if not len(rows) or not len(faces):
        return rows
    scene, center = built
    n = normals[rows]
    origins = points[rows] + n * (OFFSET * radius) - center
    directions = n.astype(np.float32)
    face = np.empty(len(rows), np.int64)
    distance = np.empty(len(rows))

    def block(part):
        hit = scene.run(origins[part], directions[part], output=1)
        face[part] = hit["primID"]
        distance[part] = hit["tfar"]
    in_threads(len(rows), block)
    met = face >= 0
    tri = vertices[faces[face[met]]]
    facing = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), n[met])
    hidden = np.zeros(len(rows), bool)
    hidden[met] = (facing > 0) | (distance[met] < first)
    return rows[hidden]
