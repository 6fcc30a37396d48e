"""UV seams: where they are, and AO maps stitched along them so that a viewer reads one value there.

A UV seam is an edge that two faces share in space but not in the layout.  A viewer reads the map
bilinearly (texel centres at (i + 0.5) / W), so a point on a seam is read from four texels on one side and
four on the other; each side's texels hold AO at points up to a texel away from the edge, on its own
texel grid, so where AO varies quickly the two reads differ and the seam shows as a line (on spot at
512^2: 0.009 on average, up to 0.13).

``find_seams`` finds every seam of a plan's images and classifies it: **smooth** where both sides have the
same normals at both ends (a seam cut through one smooth surface: the two sides must read the same), else
**hard** (a hard edge: the sides may differ, each should read its own face's AO).  ``stitched`` then moves
the texels under the smooth seams' reads, as little as it can, until the reads agree: the least-squares
"seam erasure" of Liu, Ferguson, Jacobson and Gingold (Seamless, ACM TOG 2017):

    min_x  sum over seam points (read_0(x) - read_1(x))^2  +  MU^2 |x - x0|^2

over the texels the reads touch (x0: the baked values), solved as one sparse symmetric system (scipy).
The points are spaced at most half a texel apart along each edge, on the finer side, so the reads agree
along the whole edge, not only where they were enforced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from aobake.io.image import bilinear, bilinear_taps

SMOOTH_COS = 0.999  # normals of the two sides closer than this (cosine) at both ends: a smooth seam
MU = 0.2            # the weight of staying at the baked value against agreeing across the seam
SPACING = 0.5       # texels between the points along a seam where the reads are made to agree
CG_TOLERANCE = 1e-3  # relative residual (bunny.ply's seams: 0.0013 apart on average, as at 1e-4)
CG_STEPS = 2000


@dataclass(frozen=True)
class Seams:
    """Points on seams, each seen from both sides.

    image:  (S,) int64 the AO image (``UvPlan.groups`` index).
    uv:     (S, 2, 2) the point's UVs on side 0 and side 1 (glTF convention, in the image's tile).
    smooth: (S,) bool on a seam of one smooth surface (else a hard edge).
    """

    image: np.ndarray
    uv: np.ndarray
    smooth: np.ndarray

    def read(self, images, plan) -> np.ndarray:
        """(S, 2) what each side reads: bilinear, repeating for a model's own UVs, clamped for an atlas."""
        out = np.empty((len(self.image), 2))
        for g, image in enumerate(images):
            pick = self.image == g
            values = getattr(image, "values", image)
            for side in (0, 1):
                out[pick, side] = bilinear(values, self.uv[pick, side], plan.groups[g].texcoord is not None)
        return out


def find_seams(scene, plan, normals: np.ndarray, at=None, tolerance: float = 1e-7) -> Seams:
    """Every seam of ``plan``'s images (edges of faces of one image, parts alike, meeting at the same world
    positions, within ``tolerance`` of the scene's size, but not at the same UVs); ``normals``: (V, 3) the
    normals the samples follow.  ``at``: where along each edge to place points (fractions), else every
    ``SPACING`` texels."""
    images, uvs, smooth = [], [], []
    for g, group in enumerate(plan.groups):
        corners, corner_uv, corner_normal = [], [], []
        for i in group.parts:
            part, layout = scene.parts[i], plan.layouts[i]
            first = np.unique(layout.tri_face, return_index=True)[1]  # one tile copy of each face
            rows = part.vertex_offset + layout.vertex_map[layout.faces[layout.tri_face[first]]]
            corners.append(scene.vertices[rows])
            corner_uv.append(layout.tri_uv[first])
            corner_normal.append(normals[rows])
        if not corners:
            continue
        p, uv, nrm = np.concatenate(corners), np.concatenate(corner_uv), np.concatenate(corner_normal)
        pairs = _shared_edges(p, tolerance)
        if not len(pairs):
            continue
        f0, e0, f1, e1, flip = pairs.T
        flip = flip.astype(bool)
        a0, b0 = uv[f0, e0], uv[f0, (e0 + 1) % 3]
        a1, b1 = uv[f1, e1], uv[f1, (e1 + 1) % 3]
        a1, b1 = np.where(flip[:, None], b1, a1), np.where(flip[:, None], a1, b1)  # side 1 from side 0's start
        size = np.array([group.width, group.height], np.float64)
        seam = np.abs(np.concatenate([a0 - a1, b0 - b1], axis=1)).max(axis=1) * size.max() >= 0.5
        if not seam.any():
            continue
        f0, e0, f1, e1, flip, a0, b0, a1, b1 = (x[seam] for x in (f0, e0, f1, e1, flip, a0, b0, a1, b1))
        n0a, n0b = nrm[f0, e0], nrm[f0, (e0 + 1) % 3]
        n1a = np.where(flip[:, None], nrm[f1, (e1 + 1) % 3], nrm[f1, e1])
        n1b = np.where(flip[:, None], nrm[f1, e1], nrm[f1, (e1 + 1) % 3])
        soft = (np.einsum("ij,ij->i", n0a, n1a) > SMOOTH_COS) & (np.einsum("ij,ij->i", n0b, n1b) > SMOOTH_COS)
        if at is None:  # points every SPACING texels along the longer of the two sides
            length = np.maximum(np.linalg.norm((b0 - a0) * size, axis=1), np.linalg.norm((b1 - a1) * size, axis=1))
            count = np.maximum(1, np.ceil(length / SPACING)).astype(np.int64)
            edge = np.repeat(np.arange(len(count)), count)
            t = (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + 0.5) / count[edge]
        else:
            t = np.tile(np.asarray(at, np.float64), len(a0))
            edge = np.repeat(np.arange(len(a0)), len(at))
        side0 = a0[edge] + t[:, None] * (b0[edge] - a0[edge])
        side1 = a1[edge] + t[:, None] * (b1[edge] - a1[edge])
        images.append(np.full(len(t), g, np.int64))
        uvs.append(np.stack([side0, side1], axis=1))
        smooth.append(soft[edge])
    if not images:
        return Seams(np.zeros(0, np.int64), np.zeros((0, 2, 2)), np.zeros(0, bool))
    return Seams(np.concatenate(images), np.concatenate(uvs), np.concatenate(smooth))


def least_squares(c, x0: np.ndarray) -> np.ndarray:
    """argmin |c x|^2 + MU^2 |x - x0|^2 (``c``: a scipy CSR matrix), from x0.

    Jacobi-preconditioned conjugate gradients on the normal equations from the baked values (the system is
    symmetric positive definite, its condition number under (8 + MU^2) / MU^2): bunny.ply's 2048^2 seams
    (80k points, 165k texels, 2.2M non-zeros) 0.85 s by sparse LU, 0.28 s so (0.47 s to a residual of 1e-4,
    for no gain)."""
    system = (c.T @ c + MU * MU * scipy.sparse.identity(c.shape[1])).tocsr()
    jacobi = scipy.sparse.diags(1.0 / system.diagonal())
    x, _ = scipy.sparse.linalg.cg(system, MU * MU * x0, x0=x0, rtol=CG_TOLERANCE, maxiter=CG_STEPS, M=jacobi)
    return x


def _shared_edges(p: np.ndarray, tolerance: float) -> np.ndarray:
    """(E, 5) rows (face, edge, other face, its edge, reversed) of edges two faces share in space: corner
    positions ``p`` (F, 3, 3) quantised to ``tolerance`` of their bounds' size, from their least corner (in
    the asset's frame: a step of ``tolerance`` times the largest coordinate put spot moved by 1e6 on a grid
    of 17 cells a side, its seams were found along edges it does not have, and its map changed by up to 61
    8-bit steps); edge k runs from corner k to corner k + 1."""
    corners = p.reshape(-1, 3)
    lo = corners.min(axis=0) if len(corners) else np.zeros(3)
    size = float(np.linalg.norm(corners.max(axis=0) - lo)) if len(corners) else 0.0
    key = np.round((p - lo) / (max(size, 1e-300) * tolerance)).astype(np.int64)
    start = key.reshape(-1, 3)
    end = key[:, [1, 2, 0]].reshape(-1, 3)
    swap = _greater(start, end)
    lo, hi = np.where(swap[:, None], end, start), np.where(swap[:, None], start, end)
    order = np.lexsort(np.column_stack([lo, hi]).T[::-1])
    lo, hi, swap = lo[order], hi[order], swap[order]
    same = np.all(lo[1:] == lo[:-1], axis=1) & np.all(hi[1:] == hi[:-1], axis=1)
    k = np.flatnonzero(same)
    first, second = order[k], order[k + 1]
    return np.column_stack([first // 3, first % 3, second // 3, second % 3, swap[k] != swap[k + 1]])


def _greater(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise lexicographic a > b of (M, 3) integer keys."""
    out = np.zeros(len(a), bool)
    decided = np.zeros(len(a), bool)
    for c in range(a.shape[1]):
        gt, lt = (a[:, c] > b[:, c]) & ~decided, (a[:, c] < b[:, c]) & ~decided
        out |= gt
        decided |= gt | lt
    return out


def stitched(values: np.ndarray, uv: np.ndarray, repeat: bool, solve=None) -> np.ndarray:
    """``values`` (H, W) with the texels under the reads of seam points ``uv`` (S, 2, 2) moved so that both
    sides of every point read alike (the module's least squares); float32, clipped to [0, 1].  ``solve``:
    what solves it, ``least_squares``' arguments (another backend's, the GPU's, in its place)."""
    if not len(uv):
        return values
    height, width = values.shape
    rows, cols, weights = [], [], []
    for side, sign in ((0, 1.0), (1, -1.0)):
        texel, weight = bilinear_taps(uv[:, side], width, height, repeat)
        rows.append(np.repeat(np.arange(len(uv)), 4))
        cols.append(texel.ravel())
        weights.append(sign * weight.ravel())
    cols = np.concatenate(cols)
    used, local = np.unique(cols, return_inverse=True)
    c = scipy.sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), local)), shape=(len(uv), len(used)))
    x0 = values.reshape(-1)[used].astype(np.float64)
    x = (solve or least_squares)(c, x0)
    out = values.copy()
    out.reshape(-1)[used] = np.clip(x, 0.0, 1.0)
    return out
