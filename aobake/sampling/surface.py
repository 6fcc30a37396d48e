"""Stage 2 of a least-squares vertex bake: points spread over the triangles, for the vertex fit.

A viewer interpolates vertex AO linearly over each triangle, so the vertex values that show a triangle's
AO best are those whose interpolation is nearest the AO over the whole triangle, not its AO at the three
corners (``sampling.vertexfit``).  The fit reads the AO at points over each triangle: the centroids of
the n x n subdivision of the triangle (a deterministic, stratified rule with equal weights; it
integrates linear functions exactly, so the fit of an affine signal is exact), n from the longest edge
against the radius (``STEP`` R apart, at most ``MAX_SPLIT``): AO varies over a radius, so a triangle
small against it needs one point, a large one more.  The probe normal interpolates the corners' probe
normals (their face's normal where those cancel): a hard edge's copies keep their own face's normals.

``--vertex-fit auto`` fits the parts whose triangles are large against the radius (``coarseness``) and
keeps point samples on dense meshes, where the vertices already carry the surface's AO (docs/cli.md,
"Vertex fit": the threshold, measured).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from aobake.io.scene import Scene
from aobake.sampling.vertices import Samples

STEP = 0.25        # surface samples about R / 4 apart along a triangle's longest edge
MAX_SPLIT = 12     # at most 12 x 12 = 144 samples a triangle
COARSE_EDGE = 0.25  # a triangle is coarse where its longest edge exceeds this share of R
AUTO_SHARE = 0.2   # --vertex-fit auto fits a part where coarse triangles hold more of its area than this
AUTO_ESTIMATORS = ("raytrace", "cones")  # and only with estimators of visibility (not calcAO: docs/cli.md)


@dataclass(frozen=True)
class SurfaceSamples:
    """Points over the triangles of the parts a vertex fit solves, and where each lies.

    samples: the points, their unit probe normals, ``active``, and ``part``.
    face:    (M,) int64 scene triangle of each point.
    corners: (M, 3) int64 that triangle's scene vertices.
    bary:    (M, 3) float64 barycentric weights of the point on that triangle's corners.
    weight:  (M,) float64 area the point stands for (world units squared).
    fitted:  (P,) bool, per scene part: solved by least squares (False: point samples).
    coarse:  (P,) float64 per part: the share of its area in triangles whose longest edge exceeds
             ``COARSE_EDGE`` R (what ``auto`` decides by).
    """

    samples: Samples
    face: np.ndarray
    corners: np.ndarray
    bary: np.ndarray
    weight: np.ndarray
    fitted: np.ndarray
    coarse: np.ndarray

    def __post_init__(self) -> None:
        for arr in (self.face, self.corners, self.bary, self.weight, self.fitted, self.coarse):
            arr.setflags(write=False)

    def on(self, vertices: np.ndarray) -> np.ndarray:
        """The points at the same barycentrics on ``vertices`` of the same topology (a cage's)."""
        return interpolated(self.bary, vertices[self.corners])


def coarseness(scene: Scene, radius: float) -> np.ndarray:
    """(P,) per part: the share of its area in triangles whose longest edge exceeds ``COARSE_EDGE`` R."""
    area = 0.5 * np.linalg.norm(scene.face_cross(), axis=1)
    coarse = longest_edges(scene) > COARSE_EDGE * radius
    out = np.zeros(len(scene.parts))
    for i, p in enumerate(scene.parts):
        rows = slice(p.face_offset, p.face_offset + p.face_count)
        total = area[rows].sum()
        out[i] = area[rows][coarse[rows]].sum() / total if total > 0 else 0.0
    return out


def longest_edges(scene: Scene) -> np.ndarray:
    """(F,) each triangle's longest edge, world units."""
    corners = scene.vertices[scene.faces]
    return np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1) if len(corners) \
        else np.zeros(0)


def chosen_parts(scene: Scene, radius: float, mode: str, estimator: str) -> tuple[np.ndarray, np.ndarray]:
    """(fitted, coarse) per part for ``--vertex-fit`` ``mode``: "point" none, "least-squares" every part,
    "auto" those whose coarse share exceeds ``AUTO_SHARE``, with an ``estimator`` of ``AUTO_ESTIMATORS``.

    calcAO reads the field along one line: on a large face under another part (a cube above a cube) its
    taps land inside that part and the face reads dark where a ray tracer sees a sky barely touched, while
    its vertices' lines pass beside it.  Fitted to calcAO's own AO over the faces, the vertices show that
    darkness: against ray-traced AO, least squares over calcAO was 0.70x the points' error on the deccer
    cubes, 0.98x on the city kit's building (1.68x better on the truck), so auto keeps points there; over
    the cones or rays it is 1.2x-2.5x better on every coarse asset measured (docs/cli.md, "Vertex fit")."""
    coarse = coarseness(scene, radius)
    if mode == "auto":
        return (coarse > AUTO_SHARE) & (estimator in AUTO_ESTIMATORS), coarse
    return np.full(len(scene.parts), mode == "least-squares"), coarse


def surface_samples(scene: Scene, vertices: Samples, radius: float, mode: str, estimator: str) -> SurfaceSamples:
    """The surface samples of the parts ``mode`` fits with ``estimator`` (``chosen_parts``), their normals
    interpolated from ``vertices``' probe normals (a high-to-low bake's projection normals, or the shading
    ones)."""
    fitted, coarse = chosen_parts(scene, radius, mode, estimator)
    cross = scene.face_cross()
    twice_area = np.linalg.norm(cross, axis=1)
    face_part = np.repeat(np.arange(len(scene.parts)), [p.face_count for p in scene.parts])
    take = np.flatnonzero(fitted[face_part] & (twice_area > 0)) if len(scene.faces) else np.zeros(0, np.int64)
    split = np.clip(np.ceil(longest_edges(scene)[take] / (STEP * radius)), 1, MAX_SPLIT).astype(np.int64)
    faces, barys = [], []
    for n in np.unique(split):
        rows = take[split == n]
        table = subdivision_centroids(int(n))
        faces.append(np.repeat(rows, len(table)))
        barys.append(np.tile(table, (len(rows), 1)))
    face = np.concatenate(faces) if faces else np.zeros(0, np.int64)
    bary = np.concatenate(barys) if barys else np.zeros((0, 3))
    corners = scene.faces[face]
    points = interpolated(bary, scene.vertices[corners])
    normals = interpolated(bary, vertices.normals[corners])
    length = np.linalg.norm(normals, axis=1)
    flat = length <= 1e-9  # the corners' normals cancel: the face's own
    normals[flat] = cross[face[flat]] / twice_area[face[flat], None]
    normals[~flat] /= length[~flat, None]
    weight = 0.5 * twice_area[face] / np.maximum(np.bincount(face, minlength=len(scene.faces)), 1)[face]
    samples = Samples(points=points, normals=normals, active=np.ones(len(face), bool), part=face_part[face])
    return SurfaceSamples(samples, face, corners, bary, weight, fitted, coarse)


def interpolated(bary: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(M, D): barycentric ``bary`` (M, 3) of corner values ``corners`` (M, 3, D)."""
    return (bary[:, :, None] * corners).sum(axis=1)


def subdivision_centroids(n: int) -> np.ndarray:
    """(n^2, 3) barycentric centroids of the n^2 triangles of a triangle's n x n subdivision: n(n+1)/2 upward
    (corners (i, j), (i+1, j), (i, j+1) on the lattice of step 1/n) and n(n-1)/2 downward."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = (i + j) <= n - 1
    down = (i + j) <= n - 2
    u = np.concatenate([(3 * i[up] + 1), (3 * i[down] + 2)]) / (3 * n)
    v = np.concatenate([(3 * j[up] + 1), (3 * j[down] + 2)]) / (3 * n)
    return np.column_stack([1 - u - v, u, v])


def with_surface(vertices: Samples, surface: SurfaceSamples | None) -> Samples:
    """The samples the bake evaluates: the vertices', then the surface samples' (rows V..V+M)."""
    if surface is None or not len(surface.face):
        return vertices
    s = surface.samples
    part = None if vertices.part is None else np.concatenate([vertices.part, s.part])
    return dataclasses.replace(vertices, points=np.concatenate([vertices.points, s.points]),
                               normals=np.concatenate([vertices.normals, s.normals]),
                               active=np.concatenate([vertices.active, s.active]), part=part)
