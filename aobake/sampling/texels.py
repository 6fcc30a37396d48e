"""Stage 2b of a texture bake, texels: surface samples at texel centres, and AO images back from them.

Every texel (or each of its N x N sub-samples with ``supersample``) within
half a texel diagonal of a UV triangle gets a sample: world position and
shading normal by barycentric interpolation at the sample, or at the nearest
point of the triangle when the sample lies just outside it (conservative
coverage: thin and tiny triangles still get texels, and chart edges read
the surface at the edge itself, so both sides of a seam read the same
points).  A sample near several triangles takes the nearest; triangles that
all contain it (overlapping UVs, instances of one mesh) are averaged.

Back from AO: a texel is the mean of its sub-samples.  Covered texels are then
dilated ``padding`` texels outward (each uncovered texel within that distance
copies its nearest covered texel), so bilinear filtering and the first mip
levels never read uncovered texels; texels farther out hold the image's mean
AO, so deeper mip levels average to the right brightness.  Last, the texels
under the smooth UV seams are stitched, so that both sides of a seam read the
same value (``sampling.seams``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.core.jit import njit, prange, row_bands
from aobake.io.scene import Scene
from aobake.sampling.raster import CONSERVATIVE_REACH, hit_barycentrics, rasterize
from aobake.sampling.layout import check_texture_memory
from aobake.sampling.seams import Seams, find_seams, stitched
from aobake.sampling.udim import tile_slices
from aobake.sampling.vertices import Samples
from aobake.sampling.uv import UvPlan


@dataclass(frozen=True)
class TexelSamples:
    """Samples of every AO image.

    samples: the surface points and probe normals (calcAO's input).
    image:   (N,) int64 index into ``UvPlan.groups``.
    texel:   (N,) int64 flat texel index (row * width + column) in that image.
    weight:  (N,) float64 share of the texel; weights of one covered texel sum to 1.
    seams:   the smooth UV seams of the images, where their maps are stitched (``sampling.seams``).
    tangents: (N, 4) each sample's MikkTSpace tangent (unit xyz, w = +-1) on its image's UVs
             (``sampling.tangents``), for tangent-space maps; None unless asked for.
    """

    samples: Samples
    image: np.ndarray
    texel: np.ndarray
    weight: np.ndarray
    seams: Seams | None = None
    tangents: np.ndarray | None = None

    def __post_init__(self) -> None:
        for arr in (self.image, self.texel, self.weight):
            arr.setflags(write=False)


@dataclass(frozen=True)
class AoImage:
    """One baked AO image: values (H, W) float32 in [0, 1] after padding, and which texels were baked;
    ``tiles``: a UDIM image's tiles, side by side in ``values`` (``tile_images`` splits them), else ()."""

    values: np.ndarray
    covered: np.ndarray
    tiles: tuple[int, ...] = ()

    def tile_images(self, values: np.ndarray | None = None) -> list[tuple[int | None, np.ndarray]]:
        """[(UDIM tile, its (H, H) values)] of a tiled image, or [(None, the values)]; ``values``: another
        image of the same layout (a map beside AO) split alike."""
        values = self.values if values is None else values
        if not self.tiles:
            return [(None, values)]
        return [(udim, values[:, cols]) for udim, cols in tile_slices(values.shape[1], self.tiles)]


def texel_samples(scene: Scene, plan: UvPlan, vertex_normals: np.ndarray, supersample: int = 1,
                  tangents: bool = False) -> TexelSamples:
    """Samples at the texels of every image in ``plan``; probe normals interpolate ``vertex_normals`` (V, 3);
    with ``tangents``, their MikkTSpace tangents too (``TexelSamples.tangents``).

    Refused (``ResourceError``) before rasterising when the samples would not fit in memory.
    """
    check_texture_memory(plan, supersample)
    face_normals = scene.face_cross()
    length = np.linalg.norm(face_normals, axis=1, keepdims=True)
    face_normals = np.divide(face_normals, length, out=np.zeros_like(face_normals), where=length > 0)
    out, frames = [], []  # per image: (points, normals, active, image, texel, weight, part); (tangents)
    for g, group in enumerate(plan.groups):
        if not group.parts:
            continue
        n, row = supersample, group.width * supersample
        # One raster pass over every part's triangles: its hits run part by part (triangle order).
        first = np.cumsum([0] + [len(plan.layouts[i].tri_uv) for i in group.parts])
        tri = np.concatenate([plan.layouts[i].tri_uv for i in group.parts]) * (group.width, group.height)
        hits = rasterize(tri, group.width, group.height, n, CONSERVATIVE_REACH)
        keep, hit_weight = _nearest(hits.sample, hits.dist, row, n, group.width)
        ends = np.searchsorted(hits.tri, first)  # each part's first hit
        # The image's arrays are allocated once, and each part's kept hits written into its slice.
        rows = np.flatnonzero(keep)
        starts = np.searchsorted(rows, ends)
        kept = len(rows)
        points, normals, active = np.empty((kept, 3)), np.empty((kept, 3)), np.empty(kept, np.bool_)
        part_of, texel, weight = np.empty(kept, np.int64), np.empty(kept, np.int64), np.empty(kept)
        frame = np.empty((kept, 4)) if tangents else None
        for k, i in enumerate(group.parts):
            part, layout = scene.parts[i], plan.layouts[i]
            mine = slice(starts[k], starts[k + 1])
            flat = face_normals[part.face_offset: part.face_offset + part.face_count]
            # Only the kept hits are interpolated, in one pass (no (M, 3) temporaries for the others).
            _surface_at(rows[mine], hits.tri, hits.sample, hit_weight, tri, n, row, group.width, first[k],
                        layout.tri_face, part.vertex_offset + layout.vertex_map[layout.faces], scene.vertices,
                        vertex_normals, flat, points[mine], normals[mine], active[mine], texel[mine], weight[mine])
            part_of[mine] = i
            if tangents:
                frame[mine] = _tangents_at(scene, part, layout, vertex_normals, rows[mine], hits, hit_weight, tri,
                                           n, row, group.width, first[k], group.texcoord)
        frames.append(frame)
        del hits, keep, hit_weight, rows
        out.append((points, normals, active, np.full(kept, g, np.int64), texel, weight, part_of))
    if not out:
        empty3, empty = np.zeros((0, 3)), np.zeros(0, np.int64)
        return TexelSamples(Samples(empty3, empty3.copy(), np.zeros(0, bool)), empty, empty.copy(), np.zeros(0))
    points, normals, active, image, texel, weight, part_of = (_join(list(a)) for a in zip(*out))
    seams = find_seams(scene, plan, vertex_normals)
    smooth = seams.smooth
    seams = Seams(seams.image[smooth], seams.uv[smooth], smooth[smooth])
    return TexelSamples(Samples(points, normals, active, part=part_of), image, texel, weight, seams,
                        _join(frames) if tangents else None)


def _tangents_at(scene, part, layout, vertex_normals, rows, hits, hit_weight, tri, n, row, width, first, texcoord):
    """(m, 4) the tangents (``sampling.tangents``: the file's on its UV set ``texcoord``, or MikkTSpace's) of ``part``
    on ``layout``'s UVs at its kept hits
    ``rows``: the corners' tangents interpolated as the normals are (``_surface_at``, other outputs dropped),
    w the face's (its three corners share it)."""
    from aobake.sampling.tangents import corner_tangents

    corners = corner_tangents(scene, part, layout, vertex_normals, texcoord).reshape(-1, 4)
    index = np.arange(len(corners)).reshape(-1, 3)
    m = len(rows)
    xyz, sign, p = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    for values, target in ((corners[:, :3], xyz), (np.pad(corners[:, 3:], ((0, 0), (0, 2))), sign)):
        values = np.ascontiguousarray(values)
        _surface_at(rows, hits.tri, hits.sample, hit_weight, tri, n, row, width, first, layout.tri_face, index, values,
                    values, np.zeros((len(index), 3)), p, target, np.empty(m, np.bool_), np.empty(m, np.int64),
                    np.empty(m))
    out = np.column_stack([xyz, np.where(sign[:, 0] < 0, -1.0, 1.0)])
    return out


def _join(arrays: list) -> np.ndarray:
    """``np.concatenate(arrays)``, without the copy for a single array."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _nearest(sample: np.ndarray, dist: np.ndarray, row: int, n: int, width: int):
    """(keep mask, weight) of hits at flat ``sample`` indices (``row`` to a sample row, ``n`` x ``n`` to a
    texel ``width`` texels wide): the rows at their sample's minimum distance are kept, and weigh
    1 / (kept rows of their sample x covered samples of their texel), so a texel's weights sum to 1."""
    if not len(sample):
        return np.zeros(0, bool), np.zeros(0)
    keep = np.empty(len(sample), np.bool_)
    weight = np.empty(len(sample))
    size = int(sample.max()) + 1
    bands = row_bands(-(-size // (row * n)), row * n, size)  # whole texel rows: a texel's samples in one band
    _nearest_kernel(sample, dist, size, row, n, width, bands, keep, weight)
    return keep, weight


@njit(cache=True, parallel=True)
def _nearest_kernel(sample, dist, size, row, n, width, bands, keep, weight):
    """Passes over dense per-sample and per-texel arrays (a lexsort of 10M rows cost 0.5 s at 2048^2), the
    scattering ones parallel over ``bands`` of texel rows (``jit.row_bands``; benchmarks/components.py
    --bands: igea's 8192^2 layout, 2 cores, 1.9 s in one band, 0.9 s banded)."""
    best = np.empty(size)  # filled band by band, in parallel
    count = np.empty(size, np.int32)
    covered = np.zeros(_texel(size - 1, row, n, width) + 1 if n > 1 else 0, np.int32)  # n = 1: one sample a texel
    for b in prange(len(bands) - 1):
        lo, hi = bands[b], bands[b + 1]
        best[lo:hi] = np.inf
        count[lo:hi] = 0
        for i in range(len(sample)):
            s = sample[i]
            if lo <= s < hi and dist[i] < best[s]:
                best[s] = dist[i]
        for i in range(len(sample)):
            s = sample[i]
            if lo <= s < hi:
                keep[i] = dist[i] <= best[s] + 1e-9
                if keep[i]:
                    count[s] += 1
        if n > 1:
            for s in range(lo, hi):
                if count[s]:
                    covered[_texel(s, row, n, width)] += 1
    for i in prange(len(sample)):
        if not keep[i]:
            weight[i] = 0.0
        elif n > 1:
            weight[i] = 1.0 / (count[sample[i]] * covered[_texel(sample[i], row, n, width)])
        else:
            weight[i] = 1.0 / count[sample[i]]


@njit(cache=True, inline="always")
def _texel(sample, row, n, width):
    """The texel (y * width + x) of flat sample index ``sample`` (y * row + x on the n-times-finer grid)."""
    return (sample // row // n) * width + (sample % row) // n


@njit(cache=True, parallel=True)
def _surface_at(rows, hit_tri, hit_sample, hit_weight, tri, n, row, width, first, tri_face, corner, vertices,
                vertex_normals, flat, p, normal, active, texel, weight):
    """Position ``p``, unit probe ``normal``, ``active``, ``texel`` and ``weight`` of hits ``rows`` (of
    triangles ``first`` on, in ``tri``, the texel-space triangles rasterised at ``n`` samples a texel,
    ``row`` to a sample row, ``width`` texels to an image row): barycentric sums over the corners of their
    triangle's face, sum_k b[k] * X[corner[face, k]], with the barycentrics the raster pass found
    (``raster.hit_barycentrics``); a normal that cancels (opposed vertex normals, under 1e-6) takes the
    face's ``flat`` normal (zero for a degenerate face: inactive)."""
    for r in prange(len(rows)):
        h = rows[r]
        t = hit_tri[h]
        texel[r] = _texel(hit_sample[h], row, n, width)
        weight[r] = hit_weight[h]
        b = hit_barycentrics(tri, t, hit_sample[h] % row, hit_sample[h] // row, n)
        face = tri_face[t - first]
        for a in range(3):
            pa = 0.0
            na = 0.0
            for k in range(3):
                pa += b[k] * vertices[corner[face, k], a]
                na += b[k] * vertex_normals[corner[face, k], a]
            p[r, a] = pa
            normal[r, a] = na
        length = np.sqrt(normal[r, 0] * normal[r, 0] + normal[r, 1] * normal[r, 1] + normal[r, 2] * normal[r, 2])
        for a in range(3):
            normal[r, a] = normal[r, a] / length if length > 1e-6 else flat[face, a]
        active[r] = normal[r, 0] * normal[r, 0] + normal[r, 1] * normal[r, 1] + normal[r, 2] * normal[r, 2] > 0.25


def ao_images(texels: TexelSamples, ao: np.ndarray, plan: UvPlan, padding: int,
              solve=None) -> tuple[AoImage, ...]:
    """The AO images: texel means of ``ao`` (one value per sample; or (N, C): images (H, W, C), the
    covered texels' nearest found once for all channels), dilated by ``padding`` texels, stitched along smooth
    seams (``sampling.seams``; ``solve``: what solves the stitch, ``stitched``'s)."""
    ao = np.asarray(ao, np.float64)
    out = []
    for g, group in enumerate(plan.groups):
        images, nearest = [], None
        for values in (ao[:, None] if ao.ndim == 1 else ao).T:  # (an empty bake too: no reshape of 0 rows)
            total, weight = np.zeros((group.height, group.width)), np.zeros((group.height, group.width))
            _texel_sums(texels.image, texels.texel, texels.weight, np.ascontiguousarray(values), g,
                        row_bands(group.height, group.width), total, weight)
            covered = weight > 0.5
            image = np.empty((group.height, group.width), np.float32)
            # a UDIM strip is padded tile by tile: no tile reads another's texels (``sampling.udim``)
            for k, (_, cols) in enumerate(tile_slices(group.width, group.tiles or (None,))):
                if covered[:, cols].any() and not covered[:, cols].all():
                    nearest = nearest or {}
                    nearest[k] = nearest.get(k) or nearest_covered(covered[:, cols])
                    _dilate(total[:, cols], weight[:, cols], *nearest[k], padding * padding, image[:, cols])
                else:
                    image[:, cols] = _means(total[:, cols], weight[:, cols])
            if texels.seams is not None:
                image = stitched(image, texels.seams.uv[texels.seams.image == g], group.texcoord is not None,
                                 solve)
            images.append(image)
        out.append(AoImage(images[0] if ao.ndim == 1 else np.stack(images, axis=-1), covered, group.tiles))
    return tuple(out)


def _means(total: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """float32 weighted means clipped to [0, 1]; 1 where nothing was baked."""
    values = np.divide(total, weight, out=np.ones_like(total), where=weight > 0.5)
    return np.clip(values, 0, 1).astype(np.float32)


@njit(cache=True, parallel=True)
def _texel_sums(image, texel, weight, ao, g, bands, total, weights):
    """total[texel] += weight * ao and weights[texel] += weight over the samples of image ``g``, parallel
    over ``bands`` of texel rows (``jit.row_bands``), each summing in the samples' order."""
    flat_total, flat_weight = total.reshape(-1), weights.reshape(-1)
    for b in prange(len(bands) - 1):
        lo, hi = bands[b], bands[b + 1]
        for s in range(len(texel)):
            t = texel[s]
            if lo <= t < hi and image[s] == g:
                flat_total[t] += weight[s] * ao[s]
                flat_weight[t] += weight[s]


@njit(cache=True, parallel=True)
def _dilate(total, weight, d2, iy, ix, reach2, image):
    """image: each covered texel's mean; an uncovered one within sqrt(reach2) of its nearest covered
    texel (iy, ix) copies that texel's mean; the others the mean over covered texels.  Clipped to [0, 1]."""
    height, width = total.shape
    row_sum = np.zeros(height)
    row_count = np.zeros(height)
    for y in prange(height):
        for x in range(width):
            if weight[y, x] > 0.5:
                row_sum[y] += total[y, x] / weight[y, x]
                row_count[y] += 1.0
    mean = row_sum.sum() / max(row_count.sum(), 1.0)
    for y in prange(height):
        for x in range(width):
            if weight[y, x] > 0.5:
                v = total[y, x] / weight[y, x]
            elif d2[y, x] <= reach2:
                v = total[iy[y, x], ix[y, x]] / weight[iy[y, x], ix[y, x]]
            else:
                v = mean
            image[y, x] = min(max(v, 0.0), 1.0)


def nearest_covered(covered: np.ndarray):
    """(squared distance, row, column) of the nearest True texel of ``covered`` (H, W) from every texel:
    the exact Euclidean feature transform (scipy's ``distance_transform_edt(return_indices=True)``; ties may
    pick another texel at the same distance), separable as in Felzenszwalb and Huttenlocher (2012), in two
    compiled passes parallel over columns, then rows (about 15x faster than scipy's single thread at 2048^2)."""
    covered = np.ascontiguousarray(covered, np.bool_)
    height, width = covered.shape
    # int32 throughout (half the memory traffic): squared distances up to 2 * 16384^2 fit
    column = np.empty((height, width), np.int32)
    _nearest_in_columns(covered, column)
    d2 = np.empty((height, width), np.int32)
    iy = np.empty((height, width), np.int32)
    ix = np.empty((height, width), np.int32)
    _nearest_in_rows(column, d2, iy, ix)
    return d2, iy, ix


@njit(cache=True, parallel=True)
def _nearest_in_columns(covered, column):
    """column[y, x]: the row of the nearest covered texel in column x (-1: none).  Sweeps down and up
    rows, over blocks of 64 columns in parallel (row-major memory is read along rows)."""
    height, width = covered.shape
    for block in prange((width + 63) // 64):
        x0, x1 = block * 64, min(width, block * 64 + 64)
        last = np.full(x1 - x0, -1, np.int32)
        for y in range(height):
            for x in range(x0, x1):
                if covered[y, x]:
                    last[x - x0] = y
                column[y, x] = last[x - x0]
        last[:] = -1
        for y in range(height - 1, -1, -1):
            for x in range(x0, x1):
                if covered[y, x]:
                    last[x - x0] = y
                up = last[x - x0]
                if up >= 0 and (column[y, x] < 0 or up - y < y - column[y, x]):
                    column[y, x] = up


@njit(cache=True, parallel=True)
def _nearest_in_rows(column, d2, iy, ix):
    """Per row y, the lower envelope of the parabolas (x - q)^2 + (y - column[y, q])^2 over the columns q
    that have a covered texel; its minimiser at every x is the nearest covered texel."""
    height, width = column.shape
    big = np.int32(2 ** 31 - 1)
    for y in prange(height):
        site = np.empty(width, np.int64)   # columns whose parabolas form the envelope
        start = np.empty(width + 1)        # where each takes over
        cost = np.empty(width, np.int64)   # (y - column)^2 of each column
        k = -1
        for q in range(width):
            if column[y, q] < 0:
                continue
            cost[q] = (y - column[y, q]) ** 2
            s = -np.inf  # where q's parabola drops below the envelope's last one
            while k >= 0:
                p = site[k]
                s = ((cost[q] + q * q) - (cost[p] + p * p)) / (2.0 * (q - p))
                if s > start[k]:
                    break
                k -= 1
                s = -np.inf
            k += 1
            site[k] = q
            start[k] = s
        if k < 0:
            for x in range(width):
                d2[y, x] = big
                iy[y, x] = 0
                ix[y, x] = 0
            continue
        j = 0
        for x in range(width):
            while j < k and start[j + 1] <= x:
                j += 1
            q = site[j]
            d2[y, x] = (x - q) ** 2 + cost[q]
            iy[y, x] = column[y, q]
            ix[y, x] = q
