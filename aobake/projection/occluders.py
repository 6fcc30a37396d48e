"""What occludes a bake: the scene itself, the high-poly source, the low-poly mesh or both, and the floor.

The floor (``--floor``) is the contact shadow of a prop standing on the ground: a square of two
triangles in the plane ``up . x = height``, reaching 2 R + one cell past the scene's footprint, added to
the occluders only.  Every tap lies within R of its sample, so within the square the field is the
minimum of the scene's distance and the plane's, as a plane would give; the square is an open sheet, so
it stays out of the sign, and no sample lies on it.  A bake without ``--floor`` pays nothing.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from aobake.core.errors import SettingsError
from aobake.io.scene import Part, Scene

FLOOR_NAME = "aobake floor"


def join_scenes(scenes: list[Scene], source: Path | None = None) -> Scene:
    """One scene of ``scenes``' parts, in order (no glTF document: it is never written)."""
    if len(scenes) == 1:
        return scenes[0]
    parts, v_at, f_at = [], 0, 0
    for scene in scenes:
        for p in scene.parts:
            parts.append(dataclasses.replace(p, vertex_offset=p.vertex_offset + v_at, face_offset=p.face_offset + f_at))
        v_at += len(scene.vertices)
        f_at += len(scene.faces)
    offsets = np.cumsum([0] + [len(s.vertices) for s in scenes[:-1]])
    return Scene(vertices=np.concatenate([s.vertices for s in scenes]),
                 normals=np.concatenate([s.normals for s in scenes]),
                 faces=np.concatenate([s.faces + o for s, o in zip(scenes, offsets)]),
                 parts=tuple(parts), source=Path(source or scenes[0].source), format="merged",
                 warnings=tuple(w for s in scenes for w in s.warnings))


def floor_height(setting, scene: Scene, up: np.ndarray) -> float | None:
    """The floor's height along ``up``: None for "off", the scene's lowest point for "auto", or the number."""
    if setting in (None, "off"):
        return None
    if setting == "auto":
        used = scene.vertices[scene.used] if len(scene.faces) else scene.vertices
        return float((used @ up).min()) if len(used) else 0.0
    return float(setting)


def with_floor(scene: Scene, up: np.ndarray, height: float, reach: float) -> Scene:
    """``scene`` and a floor square at ``height`` along ``up``, ``reach`` past the scene's footprint."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t = np.cross(up, helper)
    t /= np.linalg.norm(t)
    b = np.cross(up, t)
    lo, hi = scene.bounds
    center = (lo + hi) / 2
    half = float(np.linalg.norm(hi - lo)) / 2 + reach
    base = center - (center @ up - height) * up
    corners = np.array([base + half * (s * t + r * b) for s, r in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int64)
    if np.cross(corners[1] - corners[0], corners[2] - corners[0]) @ up < 0:
        faces = faces[:, ::-1]
    floor = Scene(vertices=corners, normals=np.tile(up, (4, 1)), faces=faces,
                  parts=(Part(None, None, None, FLOOR_NAME, 0, 4, 0, 2),), source=scene.source, format="floor")
    joined = join_scenes([scene, floor], scene.source)
    return dataclasses.replace(joined, format=scene.format)


def occluder_scene(scene: Scene, high: Scene | None, settings, radius: float, height_of: Scene | None = None) -> Scene:
    """The scene whose field the estimator reads: ``scene`` (a self-bake), or for a high-to-low bake
    HIGH, LOW or both (HIGH's parts first, so a projected sample's part stays valid), and the floor
    (``auto``: under ``height_of``, default the source the AO is of)."""
    if high is None:
        out = scene
    else:
        out = {"high": high, "low": scene, "both": None}[settings.occluders]
        if out is None:
            out = join_scenes([high, scene], high.source)
    up = np.asarray(settings.up_vector)
    height = floor_height(settings.floor, height_of or (high if high is not None else scene), up)
    if height is None:
        return out
    if not len(out.faces):
        raise SettingsError("--floor: the scene has no triangles to stand on a floor")
    return with_floor(out, up, height, 2 * radius + settings.cell_ratio * radius)


def part_scene(scene: Scene, indices) -> Scene:
    """The scene of ``scene``'s parts ``indices`` alone (in that order)."""
    pieces = []
    for i in indices:
        p = scene.parts[i]
        rows = slice(p.vertex_offset, p.vertex_offset + p.vertex_count)
        pieces.append(Scene(vertices=scene.vertices[rows], normals=scene.normals[rows], faces=scene.part_faces(p),
                            parts=(dataclasses.replace(p, vertex_offset=0, face_offset=0),), source=scene.source,
                            format=scene.format))
    return join_scenes(pieces, scene.source) if len(pieces) > 1 else pieces[0]


def occluder_jobs(scene: Scene, high, groups, probes, settings, radius: float) -> list:
    """(occluder scene, samples) pairs to evaluate: one for the whole bake, or, for a high-to-low bake with
    ``occlusion="group"``, one per bake group, each with its group's occluding parts and samples (the
    samples' ``part`` then indexes that group's scene)."""
    if high is None:
        return [(occluder_scene(scene, None, settings, radius), probes)]
    sample_group = groups.high[probes.part]  # the group of the high part each sample landed on
    if settings.occluders == "low":  # the projected samples' parts are HIGH's: no analysis of them
        probes = dataclasses.replace(probes, part=None)
    if settings.occlusion == "scene" or len(groups.names) == 1:
        return [(occluder_scene(scene, high.scene, settings, radius), probes)]
    jobs = []
    for g in range(len(groups.names)):
        highs = [int(i) for i in np.flatnonzero(groups.high == g)] if settings.occluders != "low" else []
        lows = [int(i) for i in np.flatnonzero(groups.low == g)] if settings.occluders != "high" else []
        if not highs and not lows:
            continue
        pieces = ([part_scene(high.scene, highs)] if highs else []) + ([part_scene(scene, lows)] if lows else [])
        occluders = join_scenes(pieces, high.scene.source)
        mine = probes.active & (sample_group == g)
        part = None
        if probes.part is not None:
            remap = np.zeros(len(high.scene.parts), np.int64)
            remap[highs] = np.arange(len(highs))
            part = np.where(mine, remap[probes.part], 0)
        samples = dataclasses.replace(probes, active=mine, part=part)
        jobs.append((occluder_scene(occluders, None, settings, radius, height_of=high.scene), samples))
    return jobs

