"""Probe normals that point into a solid (inconsistent winding, flipped file normals), found and turned."""

from __future__ import annotations

import numpy as np



def turned(normals: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``normals`` with ``rows`` negated: a copy where there are any, else ``normals`` itself."""
    if not len(rows):
        return normals
    normals = normals.copy()
    normals[rows] *= -1
    return normals


def turn_inward_normals(field, exact, scene, samples, normals: np.ndarray, h: float) -> np.ndarray:
    """The samples whose probe normals (``normals``) point into a solid, to be turned.

    Only parts that show how it can happen are checked: inconsistent winding, or file normals that
    disagree with the winding.  There a sample is turned when its first tap (at height ``h`` along the
    normal) lies inside by more than half the tap's height (read from ``field``: free) and the point as far behind it lies outside by as much
    (one exact query per suspect); a crease, a thin wall, a sheet or a part pushed into another never
    qualifies.
    """
    on = np.flatnonzero(samples.active)
    if not len(on) or samples.part is None:
        return np.zeros(0, np.int64)
    present = np.flatnonzero(np.bincount(samples.part[on], minlength=len(scene.parts)))
    doubtful = [i for i in present if _doubtful_normals(scene, scene.parts[i])]  # (0.08 s on 1.1M faces)
    if not doubtful:
        return np.zeros(0, np.int64)
    on = on[np.isin(samples.part[on], doubtful)]
    first = np.asarray(field(samples.points[on] + h * normals[on]))
    suspects = on[np.nan_to_num(first, nan=0.0) < -0.5 * h]
    if not len(suspects):
        return np.zeros(0, np.int64)
    behind = samples.points[suspects] - h * normals[suspects] - exact.center
    return suspects[exact.band(behind, 2 * h) > 0.5 * h]


def _doubtful_normals(scene, part) -> bool:
    """The part's winding is inconsistent (an edge used twice in the same direction), or its file normals
    point against its winding at more than 1% of (up to 4096) faces."""
    faces = scene.part_faces(part)
    if not len(faces):
        return False
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = edges[:, 0] * np.int64(part.vertex_count) + edges[:, 1]
    keys.sort()  # (a sort: numpy 2.4's np.unique of ints is 100x slower here)
    if (keys[1:] == keys[:-1]).any():
        return True
    given = scene.normals[part.vertex_offset: part.vertex_offset + part.vertex_count]
    pick = np.linspace(0, len(faces) - 1, min(len(faces), 4096)).astype(np.int64)
    corner = given[faces[pick]].sum(axis=1)
    cross = scene.face_cross()[part.face_offset + pick]
    known = np.isfinite(corner).all(axis=1) & (np.linalg.norm(cross, axis=1) > 0)
    return bool(known.any() and ((corner[known] * cross[known]).sum(axis=1) < 0).mean() > 0.01)
