"""The winding number of a large closed shell by counting ray crossings, in the Embree scene a bake has.

The field's sign is the generalized winding number w (``fields.exact``): inside where |w| > 1/2.  For a
surface without boundary, w is an integer, and every ray from a point crosses the surface w more times
outward than inward: w = sum over the crossings of sign(n . d).  So where the solid is **one closed
shell** (every directed edge matched by its reverse, ``closed_shell``), two rays give w exactly, in the
Embree scene that the high-to-low projection and the hidden samples' rays already trace (one scene of the
mesh: ``geometry.rays.embree_scene``).  libigl's tree (``FastWindingNumberBVH``) is not built: on the
1.6M-triangle scan that was 1.5 s and 330 MB, the largest of the bake's structures.

- **One manifold shell, not several closed ones**: two closed shells that touch along coplanar faces (a
  box on a slab, or two boxes stacked on shared vertices: an edge of four triangles) hold opposite faces
  at one distance along a ray, and a first-hit query returns only one of them, which loses a crossing;
  within one shell whose every edge joins two triangles, faces do not lie on each other.  Several shells,
  open meshes, soups, meshes split at UV seams (told by vertex index): libigl's tree, as before.
- **Robust to a ray's accident**: a ray through an edge or a silhouette may lose or add a crossing, so w
  is the count of two fixed directions where they agree and the majority of three where they do not.
- **Where it pays**: shells of ``MIN_TRIANGLES`` or more (the tree's build is then seconds); on smaller
  ones libigl's tree costs milliseconds and the bake may trace no ray at all.
"""

from __future__ import annotations

import numpy as np

from aobake.core.jit import njit, use_kernel
from aobake.geometry.rays import in_threads

MIN_TRIANGLES = 200_000  # a shell this large is signed by crossings (libigl's tree: 1.5 s on 1.6M)
STEP = 1e-6        # after a crossing, a ray goes on this fraction of the scene's extent past it
MAX_CROSSINGS = 4096  # a ray that crosses more stops there (never reached by a mesh seen)
# Two fixed directions, far from the axes and from each other (axis-aligned rays run along the edges of
# grids and the vertices of symmetric meshes), and a third where they disagree.
DIRECTIONS = np.array([[0.5427, 0.3162, 0.7781], [-0.6631, 0.6886, -0.2934], [0.2151, -0.8709, -0.4418]])
DIRECTIONS /= np.linalg.norm(DIRECTIONS, axis=1, keepdims=True)


def closed_shell(faces: np.ndarray, vertex_count: int) -> bool:
    """True where ``faces`` form one closed shell: each directed edge (a, b) is used once and its reverse
    (b, a) once (every edge between exactly two triangles, oppositely oriented: no boundary, no wall
    inside, as two boxes stacked on shared vertices would hold), and every triangle is reached from every
    other across shared vertices.  By vertex index: a mesh split at UV seams is not one shell here."""
    faces = np.ascontiguousarray(faces, np.int64)
    if not len(faces) or vertex_count >= 2 ** 31 or faces.min() < 0 or faces.max() >= vertex_count:
        return False
    if not use_kernel(len(faces)):
        return _closed_shell_numpy(faces, int(vertex_count))
    return bool(_closed_shell(faces, int(vertex_count)))


def _closed_shell_numpy(faces: np.ndarray, n: int) -> bool:
    """``_closed_shell``'s test with numpy and scipy (a small mesh's: numba's start costs more): the
    directed edges, each once, are their own reverses as a set; one connected piece."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    forward, backward = np.sort(a * n + b), np.sort(b * n + a)
    if (forward[1:] == forward[:-1]).any() or not np.array_equal(forward, backward):
        return False
    used = np.unique(a)
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return bool(len(np.unique(label[used])) == 1)


class CrossingWinding:
    """The winding number of one closed shell by ray crossings, with the interface of libigl's
    ``FastWindingNumberBVH`` that ``ExactSdf`` calls (``winding_number(points, accuracy)``, at points in
    the ``ExactSdf``'s coordinates: the world shifted by its ``center``)."""

    def __init__(self, built, center: np.ndarray, extent: float):
        """``built``: the shell's ``embree_scene`` (scene, its centre); ``center``: the caller's."""
        self.scene, embree_center = built
        self.shift = np.asarray(center, np.float64) - embree_center  # caller's coordinates -> the scene's
        self.step = STEP * max(float(extent), 1e-30)

    def winding_number(self, points: np.ndarray, accuracy: float = 2.0) -> np.ndarray:
        """(N,) w at ``points`` (N, 3): exact integers (``accuracy`` is libigl's, unused)."""
        q = np.asarray(points, np.float64) + self.shift
        first, second = (self._count(q, d) for d in DIRECTIONS[:2])
        w = first.copy()
        split = np.flatnonzero(first != second)
        if len(split):
            third = self._count(q[split], DIRECTIONS[2])
            a, b = first[split], second[split]
            middle = np.clip(third, np.minimum(a, b), np.maximum(a, b))  # (all three differ: the median)
            w[split] = np.where((third == a) | (third == b), third, middle)
        return w.astype(np.float64)

    def _count(self, q: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Outward minus inward crossings of the rays from ``q`` along ``direction`` (in blocks, a thread
        each: embreex releases the GIL)."""
        count = np.zeros(len(q), np.int64)
        d32 = direction.astype(np.float32)

        def block(rows):
            start = q[rows]
            travelled = np.zeros(len(start))
            live = np.arange(len(start))
            for _ in range(MAX_CROSSINGS):
                if not len(live):
                    break
                origins = start[live] + travelled[live, None] * direction
                res = self.scene.run(origins, np.ascontiguousarray(np.broadcast_to(d32, origins.shape)), output=1)
                hit = res["primID"] >= 0
                live = live[hit]
                count[rows.start + live] += np.sign(res["Ng"][hit] @ d32).astype(np.int64)
                travelled[live] += res["tfar"][hit] + self.step

        in_threads(len(q), block)
        return count


@njit(cache=True, nogil=True)
def _closed_shell(faces, n):
    """``closed_shell``'s test: directed edges grouped by their first vertex (a counting sort), each
    vertex's outgoing targets compared with its incoming sources as sorted lists, none twice; a union-find
    over the triangles' vertices for the one shell."""
    m = len(faces) * 3
    out_start = np.zeros(n + 1, np.int64)
    in_start = np.zeros(n + 1, np.int64)
    for f in range(len(faces)):
        for k in range(3):
            a, b = faces[f, k], faces[f, (k + 1) % 3]
            if a < 0 or a >= n or b < 0 or b >= n:
                return False
            out_start[a + 1] += 1
            in_start[b + 1] += 1
    for v in range(n):
        out_start[v + 1] += out_start[v]
        in_start[v + 1] += in_start[v]
    out_to = np.empty(m, np.int32)
    in_from = np.empty(m, np.int32)
    out_fill = out_start[:-1].copy()
    in_fill = in_start[:-1].copy()
    parent = np.arange(n).astype(np.int32)
    for f in range(len(faces)):
        for k in range(3):
            a, b = faces[f, k], faces[f, (k + 1) % 3]
            out_to[out_fill[a]] = b
            out_fill[a] += 1
            in_from[in_fill[b]] = a
            in_fill[b] += 1
            ra, rb = _root(parent, a), _root(parent, b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    shell = -1
    for v in range(n):
        lo, hi = out_start[v], out_start[v + 1]
        if hi - lo != in_start[v + 1] - in_start[v]:
            return False
        if hi == lo:
            continue  # a vertex no triangle uses
        if shell < 0:
            shell = _root(parent, v)
        elif _root(parent, v) != shell:
            return False
        _sort_in_place(out_to, lo, hi)
        _sort_in_place(in_from, in_start[v], in_start[v + 1])
        for i in range(hi - lo):
            if out_to[lo + i] != in_from[in_start[v] + i] or (i and out_to[lo + i] == out_to[lo + i - 1]):
                return False
    return shell >= 0


@njit(cache=True, nogil=True)
def _sort_in_place(a, lo, hi):
    """Insertion sort of ``a[lo:hi]``: a vertex's few edges, without an allocation."""
    for i in range(lo + 1, hi):
        x = a[i]
        j = i - 1
        while j >= lo and a[j] > x:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = x


@njit(cache=True, nogil=True)
def _root(parent, v):
    """The union-find root of ``v``, halving the path on the way."""
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v
