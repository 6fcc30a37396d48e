"""The high-to-low stage: load the high-poly source (and the cage), pair the bake groups, project.

``aobake bake LOW OUT --high HIGH`` bakes the AO of the high-poly surface onto the low-poly mesh's
vertices or texels: each low-poly sample is projected onto HIGH (``project.py``), and the estimator runs
at the high-poly point with the high-poly normal, against the field of the occluders (``occluders.py``:
HIGH by default).  Misses and fallbacks are counted, reported, and drawn by ``--miss-map``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aobake.core import budget
from aobake.core.errors import LoadError
from aobake.io.load import SUPPORTED_SUFFIXES, load_scene
from aobake.io.scene import Scene
from aobake.projection.groups import Groups, pair_groups
from aobake.projection.occluders import join_scenes
from aobake.projection.project import Projection, project, smooth_normals
from aobake.sampling.surface import SurfaceSamples
from aobake.sampling.texels import texel_samples
from aobake.sampling.uv import UvPlan
from aobake.sampling.vertices import Samples, vertex_samples

RAY_FRACTION = 0.05  # default --ray-front and --ray-back: this share of LOW's bounding-box diagonal
SCALE_MISMATCH = 10.0  # HIGH and LOW bounding boxes whose diagonals differ by more: a unit mismatch warning


@dataclass(frozen=True)
class HighSource:
    """The high-poly source: its scene (every file's parts, in order), the file of each part when it
    came as several files (a bake group per file), and its unit shading normals per vertex."""

    scene: Scene
    files: tuple[str, ...] | None
    normals: np.ndarray


def high_paths(high) -> list[Path]:
    """The files of ``--high``: a file, several files, or a folder's supported files (sorted)."""
    items = [high] if isinstance(high, (str, Path)) else list(high)
    out = []
    for item in map(Path, items):
        if item.is_dir():
            found = sorted(p for p in item.rglob("*") if p.suffix.lower() in SUPPORTED_SUFFIXES and p.is_file())
            if not found:
                raise LoadError(f"{item}: a --high folder with no mesh files ({', '.join(SUPPORTED_SUFFIXES)})")
            out += found
        else:
            out.append(item)
    if not out:
        raise LoadError("--high: no high-poly file given")
    return out


def load_high(high) -> HighSource:
    paths = high_paths(high)
    scenes = [load_scene(p) for p in paths]
    scene = join_scenes(scenes, paths[0])
    files = None
    if len(paths) > 1:
        files = tuple(p.name for p, s in zip(paths, scenes) for _ in s.parts)
    return HighSource(scene, files, vertex_samples(scene).normals)


def load_cage(path, low: Scene) -> Scene:
    """The cage: LOW's topology, pushed out (same vertices and triangles, in the same order)."""
    cage = load_scene(path)
    if len(cage.vertices) != len(low.vertices) or not np.array_equal(cage.faces, low.faces):
        raise LoadError(f"{path}: a cage must have the low-poly mesh's topology: it has {len(cage.vertices):,} "
                        f"vertices and {len(cage.faces):,} triangles, {low.source.name} {len(low.vertices):,} and "
                        f"{len(low.faces):,}" + (" (in another order)" if len(cage.faces) == len(low.faces) else "")
                        + "; export the cage from the low-poly mesh, pushed out")
    return dataclasses.replace(low, vertices=cage.vertices)


def load_sources(scene: Scene, high, cage) -> tuple[HighSource | None, Scene | None]:
    """The high-poly source and the cage of a high-to-low bake (None, None for a self-bake)."""
    if not high:
        return None, None
    return load_high(high), (load_cage(cage, scene) if cage else None)


def cage_points(cage: Scene, plan: UvPlan | None, settings, surface: SurfaceSamples | None = None) -> np.ndarray:
    """Each sample's point on the cage: the cage's vertices (and its surface at the surface samples'
    barycentrics), or its surface at the same texels."""
    if plan is None:
        return cage.vertices if surface is None or not len(surface.face) else \
            np.concatenate([cage.vertices, surface.on(cage.vertices)])
    return texel_samples(cage, plan, np.zeros_like(cage.vertices), settings.supersample).samples.points


def ray_distances(settings, low: Scene) -> tuple[float, float]:
    """(front, back) in world units: the settings, or ``RAY_FRACTION`` of LOW's diagonal."""
    default = RAY_FRACTION * low.diagonal
    return (float(settings.ray_front) if settings.ray_front is not None else default,
            float(settings.ray_back) if settings.ray_back is not None else default)


def groups_of(low: Scene, source: HighSource, settings) -> Groups:
    return pair_groups(low, source.scene, settings.low_suffix, settings.high_suffix, source.files)


def project_samples(low: Scene, samples: Samples, source: HighSource, groups: Groups, settings,
                    cage_points: np.ndarray | None = None) -> Projection:
    """Project ``samples`` of LOW (their normals: the projection directions) onto the high-poly source,
    each within its bake group; refused (``LoadError``) where nothing at all is found."""
    front, back = ray_distances(settings, low)
    high = source.scene
    budget.require(len(high.faces) * budget.BYTES_PER_RAY_TRIANGLE
                   + len(samples.points) * budget.BYTES_PER_PROJECTED_SAMPLE,
                   f"projecting {len(samples.points):,} samples onto {len(high.faces):,} high-poly triangles",
                   "use a smaller --texture, or decimate the high-poly source")
    sample_group = groups.low[samples.part] if samples.part is not None else np.zeros(len(samples.points), np.int64)
    face_group = np.repeat(groups.high, [p.face_count for p in high.parts])
    projection = project(samples.points, samples.normals, samples.active, sample_group, high, source.normals,
                         face_group, front, back, cage_points, outside_in=settings.projection == "outside-in")
    wanted = samples.active & (sample_group >= 0)
    if wanted.any() and not (projection.hit | projection.fallback).any():
        lo, hi = low.bounds
        hlo, hhi = high.bounds
        raise LoadError(f"{high.source}: no low-poly sample reaches the high-poly surface within the ray distance "
                        f"(front {front:.4g}, back {back:.4g}): the low-poly box is {_box(lo, hi)}, the high-poly "
                        f"box {_box(hlo, hhi)}; do they overlap? (--ray-front, --ray-back)")
    return projection


def project_onto(low: Scene, samples: Samples, source: HighSource, cage: Scene | None, plan: UvPlan | None,
                 settings, surface: SurfaceSamples | None = None) -> tuple[Groups, Projection]:
    """The stage: LOW's bake groups, and ``samples`` (the vertices', then ``surface``'s) projected onto the
    high-poly source (from ``cage``)."""
    groups = groups_of(low, source, settings)
    at_cage = cage_points(cage, plan, settings, surface) if cage is not None else None
    return groups, project_samples(low, samples, source, groups, settings, at_cage)


def projection_warnings(low: Scene, source: HighSource, groups: Groups, projection: Projection) -> list[str]:
    out = groups.warnings()
    ratio = source.scene.diagonal / max(low.diagonal, 1e-300)
    if ratio > SCALE_MISMATCH or ratio < 1 / SCALE_MISMATCH:
        out.append(f"the high-poly source is {ratio:.3g}x the low-poly mesh's size: a unit mismatch? (metres "
                   f"against centimetres is 100x)")
    counts = projection.counts()
    if counts["projected_fallbacks"] or counts["projected_misses"]:
        out.append(f"{counts['projected_fallbacks']:,} samples found no high-poly surface along their ray and took "
                   f"the nearest point instead; {counts['projected_misses']:,} found none within the ray distance "
                   f"(AO 1): --miss-map shows where, --ray-front/--ray-back or a --cage fixes them")
    return out


def vertex_directions(low: Scene, vertices: Samples) -> Samples:
    """LOW's vertex samples with their projection normals (smoothed across hard edges)."""
    return dataclasses.replace(vertices, normals=np.where(vertices.active[:, None],
                                                          smooth_normals(low, vertices.normals), 0.0))


def _box(lo, hi) -> str:
    return "[" + ", ".join(f"{a:.4g}" for a in lo) + "] .. [" + ", ".join(f"{b:.4g}" for b in hi) + "]"
