"""How a scene's parts bound space: inside-out rooms and solids, open sheets, two-sided samples.

The sign of the SDF (the winding number) and the direction calcAO probes in both depend on it: a room
(an inside-out shell around other geometry) bounds empty space, an inside-out solid holding nothing is
probed outward, and an open sheet bounds no inside at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np


@dataclass(frozen=True)
class Shells:
    """How parts bound space (``classify_parts``): rooms (empty inside), inside-out solids (probed
    outward), open sheets (no inside: left out of the sign)."""

    rooms: tuple[int, ...] = ()
    inverted: tuple[int, ...] = ()
    sheets: tuple[int, ...] = ()


def classify_parts(scene, settings) -> Shells:
    """The scene's rooms, inside-out solids and open sheets, as ``settings.inverted`` and ``two_sided`` ask."""
    rooms, solids = inside_out_shells(scene)
    if settings.inverted == "solid":
        rooms, solids = (), tuple(sorted(rooms + solids))
    sheets = sheet_parts(scene, scene.occluder_faces(settings.blend_occludes, exclude=rooms), settings.two_sided)
    return Shells(rooms, solids, sheets)


def sheet_parts(scene, solid_faces: np.ndarray, two_sided: str = "auto") -> tuple[int, ...]:
    """Open sheets: parts where the scene's winding numbers just in front of and behind their faces sum to
    about 0 (-1/2 and +1/2), where a surface that bounds a solid, alone or with other parts (a truck body
    and its windows), gives 0 and 1.  A sheet bounds no inside, so it is left out of the sign.

    A scene of one part is tested only when it would be baked two-sided: leaving a lone sheet out of the
    sign changes nothing (its winding number stays under 1/2), and the test costs a winding-number tree
    of the whole mesh (1.2 s on 1.1M triangles).
    """
    if len(scene.parts) == 1 and not (two_sided == "on" or (two_sided == "auto" and scene.parts[0].double_sided)):
        return ()
    probes = [(i, _beside_faces(scene, part)) for i, part in enumerate(scene.parts)]
    probes = [(i, p) for i, p in probes if p is not None]
    if not probes or not len(solid_faces):
        return ()
    points = np.concatenate([np.concatenate(p) for _, p in probes])
    w = winding_numbers(scene.vertices, solid_faces, points)
    out, at = [], 0
    for i, (front, behind) in probes:
        n = len(front)
        if abs(np.median(w[at:at + n] + w[at + n:at + 2 * n])) < 0.5:
            out.append(i)
        at += 2 * n
    return tuple(out)


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """libigl's fast winding number of the triangles (``vertices``, ``faces``) at ``points``, in coordinates
    centred on the triangles' bounds and scaled by their size: the winding number is the same wherever the
    asset stands, libigl's far from the origin was not (the truck scaled by 1e-3 and moved by 1e6 read as five
    open sheets, and its vertex AO changed by up to 239 8-bit steps)."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center, unit = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) or 1.0
    return igl.fast_winding_number(np.ascontiguousarray((vertices - center) / unit),
                                   np.ascontiguousarray(faces, np.int64),
                                   np.ascontiguousarray((np.asarray(points, np.float64) - center) / unit))


def two_sided_samples(scene, samples, sheets: tuple[int, ...], mode: str) -> np.ndarray:
    """The active samples on sheets seen from both sides: doubleSided ones ("auto"), all ("on"), none."""
    if mode == "off" or not sheets or samples.part is None:
        return np.zeros(0, np.int64)
    chosen = [i for i in sheets if mode == "on" or scene.parts[i].double_sided]
    return np.flatnonzero(np.isin(samples.part, chosen) & samples.active).astype(np.int64)


def _beside_faces(scene, part, probes: int = 512):
    """Points just in front of and just behind up to ``probes`` of the part's faces, 1e-4 of its size
    away: (front, behind), or None if it has no usable faces."""
    if part.face_count < 1:
        return None
    faces = scene.part_faces(part)
    pick = np.linspace(0, len(faces) - 1, min(len(faces), probes)).astype(np.int64)
    c = scene.face_cross()[part.face_offset + pick]
    length = np.linalg.norm(c, axis=1)
    good = length > 0
    if not good.any():
        return None
    verts = scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count]
    size = float(np.linalg.norm(np.ptp(verts[faces[pick[good]]].reshape(-1, 3), axis=0)))
    centroid = verts[faces[pick[good]]].mean(axis=1)
    step = (c[good] / length[good, None]) * (1e-4 * size)
    return centroid + step, centroid - step


def inside_out_shells(scene) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(rooms, solids): closed parts wound inside-out, around other geometry (rooms) or holding nothing
    (solids wound backwards, whose normals point into them).

    Inside-out: just in front of their faces, their own winding number is near -1.

    In front of a correctly wound closed part's faces (outside it) w = 0, and
    +1 behind them; an open sheet gives about +-1/2 or less; in front of an
    inverted shell's faces (inside it: backfacePicking.glb's cube, a room or
    sky box modelled from inside) w = -1.  Up to 512 faces per part are probed.
    Such a shell is a room only if other geometry lies inside it; an empty one
    is a solid wound backwards, and stays solid.
    """
    out, solids = [], []
    cross = scene.face_cross()
    for i, part in enumerate(scene.parts):
        if part.face_count < 4:  # a closed shell has 4 faces or more
            continue
        faces = scene.part_faces(part)
        verts = scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count]
        corner = verts[faces[:, 0]] - verts.mean(axis=0)
        if (corner * cross[part.face_offset: part.face_offset + part.face_count]).sum() >= 0:
            continue  # signed volume >= 0: not inside-out (and no winding-number tree to build)
        beside = _beside_faces(scene, part)
        if beside is None:
            continue
        verts = scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count]
        faces = scene.part_faces(part)
        w = winding_numbers(verts, faces, beside[0])
        if np.median(w) >= -0.8:  # an open sheet gives about -1/2 right in front of itself
            continue
        # A room holds something; an empty inside-out shell is a solid wound backwards (mode5's bolts).
        others = np.ones(len(scene.vertices), bool)
        others[part.vertex_offset: part.vertex_offset + part.vertex_count] = False
        others &= scene.used
        probe = scene.vertices[others]
        probe = probe[np.linspace(0, len(probe) - 1, min(len(probe), 4096)).astype(np.int64)] if len(probe) else probe
        if len(probe) and (np.abs(winding_numbers(verts, faces, probe)) > 0.5).any():
            out.append(i)
        else:
            solids.append(i)
    return tuple(out), tuple(solids)
