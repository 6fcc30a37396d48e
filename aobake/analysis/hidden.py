"""Samples hidden from a distance field: inside a solid, or under a surface nearer than the field's first read.

A field is read at taps off the surface (calcAO's first at R/13, the cones' first step too), so what lies
nearer than that is past it: a vertex or texel inside another part (a part sunk into another, a texel on
a chart's rim whose nearest point lies inside the neighbouring part) or under a layer a hair above it (a
decal, a trim panel).  One ray along each sample's normal, from just off the surface as the ray tracer's
rays start, finds them: it meets a back face (the sample is inside a solid) or a face nearer than the first
read.  The cone estimator ray traces these; ``docs/accuracy.md`` (the cone estimator) has what they cost
and change.  Faces coincident with the sample's own (a box resting exactly on a floor) may be met first
and hide the case.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from aobake.geometry.rays import OFFSET, embree_scene


class Hidden(NamedTuple):
    rows: np.ndarray  # (H,) int64 samples hidden from the field
    scene: object     # the occluders' (embree scene, centre), or None where none was built


def hidden_samples(vertices, faces, points, normals, active, radius: float, first: float) -> Hidden:
    """The active samples whose normal ray (from ``OFFSET`` R off the surface, as the ray tracer's) meets a
    back face, or any face nearer than ``first``, the field's first read."""
    rows = np.flatnonzero(active)
    if not len(rows) or not len(faces):
        return Hidden(np.zeros(0, np.int64), None)
    built = embree_scene(vertices, faces)
    scene, center = built
    n = normals[rows]
    origins = points[rows] + n * (OFFSET * radius) - center
    hit = scene.run(origins.astype(np.float32), n.astype(np.float32), output=1)
    face = np.asarray(hit["primID"], np.int64)
    met = face >= 0
    tri = vertices[faces[face[met]]]
    facing = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), n[met])
    hidden = np.zeros(len(rows), bool)
    hidden[met] = (facing > 0) | (np.asarray(hit["tfar"])[met] < first)
    return Hidden(rows[hidden], built)
