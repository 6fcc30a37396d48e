"""Least-squares vertex baking (Kavan, Bargteil and Sloan, EGSR 2011): the vertex values whose linear
interpolation is nearest the AO over the whole surface, not the AO at the vertices.

The unknowns are the vertex values x of the parts ``sampling.surface`` fitted.  They minimise

    E(x) = sum_s w_s (B_s x - f_s)^2  +  lambda sum_e w_e D_e(x)^2  +  eps sum_v A_v (x_v - p_v)^2

- data: f_s the AO at the surface samples, w_s the area each stands for, B_s x the interpolation of the
  vertex values at the sample (its barycentrics): the squared error of what a viewer shows, over the area;
- regulariser (Kavan et al.'s gradient term): D_e is the jump of the gradient across interior edge e, made
  a value (the pair of triangles unfolded into a plane; D_e = 0 where the four values are affine across it),
  weighted by the pair's area (``REGULARISER`` lambda, measured: docs/cli.md, "Vertex fit").  It keeps the
  fit from ringing (over- and undershoot beside a contact shadow) and Mach bands (kinks of the
  interpolated AO that the eye reads as lines);
- anchor: a hair (``ANCHOR``) of each vertex's own point sample p_v over its area A_v, so that a vertex
  that no sample pins down (a lone triangle's sliver) keeps the point value, and the system is positive
  definite.  Every term is zero for an affine signal on a flat mesh: its fit is exact.

Split vertices: copies of one vertex in the file that sample the same point the same way (the same part,
position and probe normal: a UV seam) are one unknown, so both sides of a seam show the same AO, as the
smooth surface there does; copies with different normals (a hard edge) are separate unknowns and the
regulariser does not cross between them: each face keeps its own AO, as each has its own light.  The
normal equations (sparse, symmetric positive definite; block-diagonal by part, since parts share no
unknowns) are solved at once by scipy's sparse LU (a conjugate-gradient solve past ``DIRECT_LIMIT``
unknowns).  Last, each value is limited to the range of the AO the fit read around it (its point sample
and the samples of its triangles): no new extremes, so nothing outside [0, 1].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from aobake.geometry.bounds import row_bounds
from aobake.io.scene import Scene
from aobake.sampling.surface import SurfaceSamples
from aobake.sampling.vertices import groups_of_equal_rows

REGULARISER = 0.1  # lambda: the gradient jumps' weight against the data's (docs/cli.md, "Vertex fit")
ANCHOR = 1e-3      # eps: the point samples' weight
DIRECT_LIMIT = 200_000  # unknowns past which conjugate gradients solve (LU's fill grows faster)


def fit_vertices(scene: Scene, surface: SurfaceSamples, normals: np.ndarray, ao: np.ndarray, active: np.ndarray,
                 regulariser: float = REGULARISER, limit: bool = True) -> np.ndarray:
    """(V,) vertex AO: ``ao[:V]`` (the point samples) where a part keeps them, the least-squares fit over
    ``ao[V:]`` (the surface samples' AO, ``active`` where evaluated) on the parts ``surface`` fitted.
    ``normals``: the vertices' probe normals (which copies of a vertex are one unknown)."""
    count = len(scene.vertices)
    point = np.asarray(ao[:count], np.float64)
    out = point.copy()
    if not len(surface.face):
        return out
    values, on = np.asarray(ao[count:], np.float64), np.asarray(active[count:], bool)
    faces = np.unique(surface.face)
    unknown, members = welded(scene, normals, faces)
    corners = unknown[scene.faces[faces]]  # (F', 3) each fitted triangle's unknowns
    local = np.searchsorted(faces, surface.face)  # each sample's row in ``faces``
    area = 0.5 * np.linalg.norm(scene.face_cross()[faces], axis=1)
    system, rhs = data_term(unknown[surface.corners[on]], surface.bary[on], surface.weight[on], values[on],
                            members)
    vertex_area = np.bincount(corners.ravel(), weights=np.repeat(area / 3, 3), minlength=members)
    anchor = _member_mean(unknown, point, members)
    system = system + sp.diags(ANCHOR * vertex_area) + regulariser * gradient_jumps(scene, faces, corners, area)
    rhs = rhs + ANCHOR * vertex_area * anchor
    x = solve(system.tocsc(), rhs, anchor)
    if limit:
        lo, hi = local_range(corners, local[on], values[on], unknown, point, members)
        x = np.clip(x, lo, hi)
    fit = unknown >= 0
    out[fit] = np.clip(x[unknown[fit]], 0.0, 1.0)
    return out


def welded(scene: Scene, normals: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """(V,) each vertex's unknown (-1: not fitted) and how many: the corners of ``faces``, copies at the
    same part, position (within 1e-9 of the scene's size) and probe normal (within 1e-6) one unknown."""
    corner = np.unique(scene.faces[faces])
    part = np.repeat(np.arange(len(scene.parts)), [p.vertex_count for p in scene.parts])[corner]
    v = scene.vertices[corner]
    lo, hi = row_bounds(v)
    quantum = max(float(np.linalg.norm(hi - lo)), 1e-300) * 1e-9
    key = np.column_stack([part, np.round((v - lo) / quantum), np.round(normals[corner] * 1e6)])
    unknown = np.full(len(scene.vertices), -1, np.int64)
    unknown[corner] = groups_of_equal_rows(key)
    return unknown, int(unknown.max()) + 1


def data_term(rows: np.ndarray, bary: np.ndarray, weight: np.ndarray, values: np.ndarray, n: int):
    """B^T W B and B^T W f for samples of AO ``values`` f with unknowns ``rows`` (M, 3), barycentrics
    ``bary`` and weights ``weight`` W: the interpolation's squared error over the area."""
    wb = bary * weight[:, None]
    system = _gram(rows, wb[:, :, None] * bary[:, None, :], n)
    return system, np.bincount(rows.ravel(), weights=(wb * values[:, None]).ravel(), minlength=n)


def _gram(cols: np.ndarray, blocks: np.ndarray, n: int):
    """The (n, n) sparse sum of each row's (k, k) ``blocks`` at its unknowns ``cols`` (rows of k)."""
    k = cols.shape[1]
    i = np.repeat(cols, k, axis=1).ravel()
    j = np.tile(cols, (1, k)).ravel()
    return sp.coo_matrix((blocks.ravel(), (i, j)), shape=(n, n)).tocsr()


def gradient_jumps(scene: Scene, faces: np.ndarray, corners: np.ndarray, area: np.ndarray):
    """sum_e w_e D_e^T D_e over the interior edges of the welded triangles ``corners`` (their scene
    ``faces``, ``area``): D_e the jump of the gradient across edge (a, b) between triangles (a, b, c) and
    (b, a, d), unfolded, as a value: (h_d (x_c - x_c') + h_c (x_d - x_d')) / (h_c + h_d), where x_c' is
    the interpolation along the edge at c's foot and h_c c's distance from the edge; w_e the pair's area
    over 3 (each triangle has 3 edges).  Edges of one triangle only (a border, a hard edge) or of more than
    two (non-manifold) carry none."""
    n = int(corners.max()) + 1
    tri = np.repeat(np.arange(len(faces)), 3)
    a, b = corners.ravel(), np.roll(corners, -1, axis=1).ravel()
    opposite = np.roll(corners, -2, axis=1).ravel()
    va, vb = scene.faces[faces].ravel(), np.roll(scene.faces[faces], -1, axis=1).ravel()
    vc = np.roll(scene.faces[faces], -2, axis=1).ravel()
    swap = a > b
    a, b, va, vb = np.where(swap, b, a), np.where(swap, a, b), np.where(swap, vb, va), np.where(swap, va, vb)
    order = np.lexsort((b, a))
    new = np.ones(len(order), bool)
    new[1:] = (a[order][1:] != a[order][:-1]) | (b[order][1:] != b[order][:-1])
    start = np.flatnonzero(new)
    pair = start[np.diff(np.append(start, len(order))) == 2]  # edges of exactly two triangles
    e1, e2 = order[pair], order[pair + 1]
    p = scene.vertices
    pa, pb = p[va[e1]], p[vb[e1]]
    s_c, h_c = _foot(pa, pb, p[vc[e1]])
    s_d, h_d = _foot(pa, pb, p[vc[e2]])
    total = np.maximum(h_c + h_d, 1e-300)
    coeff = np.column_stack([-(h_d * (1 - s_c) + h_c * (1 - s_d)), -(h_d * s_c + h_c * s_d), h_d, h_c]) / total[:, None]
    cols = np.column_stack([a[e1], b[e1], opposite[e1], opposite[e2]])
    weight = (area[tri[e1]] + area[tri[e2]]) / 3
    return _gram(cols, coeff[:, :, None] * coeff[:, None, :] * weight[:, None, None], n)


def _foot(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where c's foot lies on the edge from a to b (0 at a, 1 at b), and c's distance from its line."""
    e = b - a
    s = ((c - a) * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-300)
    return s, np.linalg.norm(c - a - s[:, None] * e, axis=1)


def _member_mean(unknown: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n,) the mean of ``values`` over each unknown's vertices."""
    fit = unknown >= 0
    total = np.bincount(unknown[fit], weights=values[fit], minlength=n)
    return total / np.maximum(np.bincount(unknown[fit], minlength=n), 1)


def solve(system, rhs: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The sparse symmetric positive-definite system's solution: LU, or conjugate gradients (Jacobi
    preconditioned, from ``start``, the point samples) past ``DIRECT_LIMIT`` unknowns."""
    if len(rhs) <= DIRECT_LIMIT:
        return spla.splu(system).solve(rhs)
    inverse = 1.0 / system.diagonal()
    x, _ = spla.cg(system, rhs, x0=start, rtol=1e-8, maxiter=2000,
                   M=spla.LinearOperator(system.shape, lambda r: inverse * r))
    return x


def local_range(corners: np.ndarray, local: np.ndarray, values: np.ndarray, unknown: np.ndarray,
                point: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per unknown: the least and greatest AO read around it: its vertices' point samples and the
    surface samples of its triangles (``local``: each sample's triangle, a row of ``corners``)."""
    face_lo = np.full(len(corners), np.inf)
    face_hi = np.full(len(corners), -np.inf)
    np.minimum.at(face_lo, local, values)
    np.maximum.at(face_hi, local, values)
    lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
    fit = unknown >= 0
    np.minimum.at(lo, unknown[fit], point[fit])
    np.maximum.at(hi, unknown[fit], point[fit])
    np.minimum.at(lo, corners.ravel(), np.repeat(face_lo, 3))
    np.maximum.at(hi, corners.ravel(), np.repeat(face_hi, 3))
    return lo, hi
