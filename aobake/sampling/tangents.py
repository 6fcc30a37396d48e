"""Tangent frames for tangent-space maps (a bent normal map): MikkTSpace, as glTF prescribes where a file
has no TANGENT, in numpy.

glTF: "When tangents are not specified, client implementations SHOULD calculate tangents using default
MikkTSpace algorithms with the specified vertex positions, normals, and texture coordinates associated
with the normal texture."  This is that algorithm (Morten Mikkelsen's mikktspace.c, genTangSpaceDefault):

- per triangle, the UV derivative dP/du (from the position and UV edges), normalised, and its UV
  orientation (the sign of the UV area);
- per corner, dP/du projected onto the plane of the corner's normal, normalised, weighted by the corner's
  angle (its edges projected onto that plane);
- corners that share a welded vertex (equal position, normal and UV, as mikktspace welds) and an
  orientation sum into one tangent, normalised; the bitangent sign w is the orientation.

Where it may differ from the reference: mikktspace splits a vertex's corners of one orientation further
when the triangles around it are not connected across edges (a vertex shared by two fans of one UV
orientation separated by mirrored ones); here they sum.  Triangles with zero UV area add nothing (mikktspace
borrows a neighbour's frame for them), and a vertex with no usable triangle gets any tangent of the normal's
plane.  tests/test_tangents.py holds this against the reference (tools/mikktspace, the npm build of
mikktspace.c) on the Duck, the water bottle and spot.

A primitive with its own TANGENT keeps it where the map is baked on the UV set its tangents go with
(``corner_tangents``): glTF's tangents go with the normal texture's set (TEXCOORD_0 without one), and a
file that has them was made with them.  On another set, or a generated layout, they are MikkTSpace's of
those UVs.

``w`` is given as glTF reads it: the reference's sign negated, as three.js's computeMikkTSpaceTangents does,
since glTF's UVs run v down (bitangent = w * cross(normal, tangent) points up the image).
"""

from __future__ import annotations

import numpy as np

from aobake.geometry.taps import tangent_frame
from aobake.sampling.vertices import groups_of_equal_rows


def mikk_tangents(positions: np.ndarray, normals: np.ndarray, uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3, 4) per-corner tangents of triangles ``faces`` (F, 3) over ``positions``, unit ``normals`` (n, 3)
    and ``uv`` (n, 2): (x, y, z) unit, w = +-1, glTF's sign (see the module's doc)."""
    p, n, t = positions[faces], _unit(normals[faces]), uv[faces]  # (F, 3, 3), (F, 3, 3), (F, 3, 2)
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    t21, t31 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    area = t21[:, 0] * t31[:, 1] - t21[:, 1] * t31[:, 0]
    orient = area > 0
    os = t31[:, 1, None] * d1 - t21[:, 1, None] * d2
    os *= np.where(orient, 1.0, -1.0)[:, None]
    usable = (np.abs(area) > np.finfo(np.float32).tiny) & (np.linalg.norm(os, axis=1) > 0)
    os = _unit(os)
    corner_os = os[:, None, :] - n * np.einsum("fki,fi->fk", n, os)[..., None]  # (F, 3, 3): onto each normal's plane
    corner_os = _unit(corner_os) * (_corner_angles(p, n) * usable[:, None])[..., None]
    key = np.column_stack([positions[faces].reshape(-1, 3), normals[faces].reshape(-1, 3), uv[faces].reshape(-1, 2),
                           np.repeat(orient, 3)])
    group = groups_of_equal_rows(key)
    sums = np.zeros((int(group.max()) + 1 if len(group) else 0, 3))
    for axis in range(3):
        sums[:, axis] = np.bincount(group, weights=corner_os.reshape(-1, 3)[:, axis], minlength=len(sums))
    tangent = sums[group]
    fallback = tangent_frame(n.reshape(-1, 3))[0]
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(length > 1e-12, tangent / np.maximum(length, 1e-300), fallback)
    w = np.where(np.repeat(orient, 3), -1.0, 1.0)  # glTF's sign: the reference's negated
    return np.column_stack([tangent, w]).reshape(-1, 3, 4)


def corner_tangents(scene, part, layout, normals: np.ndarray, texcoord: int | None) -> np.ndarray:
    """(F, 3, 4) world tangents at the corners of ``layout``'s faces of ``part``: the file's own TANGENT
    (turned into world space by its node's matrix) where the primitive has one and the map is on the UV set
    ``texcoord`` its tangents go with, else MikkTSpace's (``mikk_tangents``) over the world positions and
    ``normals`` (V, 3).  ``texcoord`` None: a generated layout."""
    own = part.vertex_offset + layout.vertex_map
    given = _file_tangents(scene, part, texcoord) if texcoord is not None else None
    if given is None:
        return mikk_tangents(scene.vertices[own], normals[own], layout.uv, layout.faces)
    return given[layout.vertex_map][layout.faces]


def _file_tangents(scene, part, texcoord: int) -> np.ndarray | None:
    """(n, 4) the primitive's TANGENT in world space (xyz by the node's linear map, normalised; w as given),
    or None where it has none, its tangents go with another UV set than ``texcoord`` (its material's
    normalTexture's), or the four components are not there."""
    doc = scene.document
    if doc is None or part.mesh is None:
        return None
    prim = doc.gltf.meshes[part.mesh].primitives[part.primitive]
    material = doc.gltf.materials[prim.material] if prim.material is not None else None
    normal = material.normalTexture if material is not None else None
    index = prim.attributes.TANGENT
    if index is None or ((normal.texCoord or 0) if normal is not None else 0) != texcoord:
        return None
    from aobake.io.load import node_world_matrices

    data = np.asarray(doc.accessor(index), np.float64)
    if data.ndim != 2 or data.shape != (part.vertex_count, 4):
        return None
    linear = node_world_matrices(doc).get(part.node, np.eye(4))[:3, :3]
    return np.column_stack([_unit(data[:, :3] @ linear.T), np.where(data[:, 3] < 0, -1.0, 1.0)])


def _corner_angles(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(F, 3) each corner's angle between its two edges, projected onto the plane of its normal."""
    out = np.empty(p.shape[:2])
    for k in range(3):
        e1 = p[:, (k + 1) % 3] - p[:, k]
        e2 = p[:, (k + 2) % 3] - p[:, k]
        nk = n[:, k]
        e1 = _unit(e1 - nk * np.einsum("fi,fi->f", nk, e1)[:, None])
        e2 = _unit(e2 - nk * np.einsum("fi,fi->f", nk, e2)[:, None])
        out[:, k] = np.arccos(np.clip(np.einsum("fi,fi->f", e1, e2), -1.0, 1.0))
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    """``v`` along its last axis made unit length (zero stays zero)."""
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def tangent_space(vectors: np.ndarray, normals: np.ndarray, tangents: np.ndarray) -> np.ndarray:
    """(N, 3) ``vectors`` in each sample's tangent frame (tangent, bitangent, normal): ``tangents`` (N, 4)
    made orthogonal to the unit ``normals`` (Gram-Schmidt), bitangent = w * cross(normal, tangent), as glTF
    and MikkTSpace's shaders build it."""
    t = tangents[:, :3] - normals * np.einsum("ni,ni->n", normals, tangents[:, :3])[:, None]
    length = np.linalg.norm(t, axis=1, keepdims=True)
    t /= np.maximum(length, 1e-300)
    bad = np.flatnonzero(length[:, 0] <= 1e-9)  # a tangent along the normal: any in its plane
    t[bad] = tangent_frame(normals[bad])[0]
    b = np.cross(normals, t)
    b[tangents[:, 3] < 0] *= -1.0
    return np.column_stack([np.einsum("ni,ni->n", vectors, t), np.einsum("ni,ni->n", vectors, b),
                            np.einsum("ni,ni->n", vectors, normals)])
