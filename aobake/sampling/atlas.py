"""Generated layouts (``--uv generate``, or where no UV set can carry a bake): xatlas charts the
primitives and packs them into one atlas for the scene that fills the size asked with the gap asked."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aobake.io.scene import Scene
from aobake.sampling.layout import PartLayout, source_faces, source_key


@dataclass(frozen=True)
class Atlas:
    """A generated layout: each source primitive's ``PartLayout`` (by source key), packed ``gap`` texels
    apart at the resolution asked; ``fits``: at the padding asked (else scaled down to fit: ``side`` is
    the side, in texels, that holds the padding)."""

    layouts: dict
    gap: float
    side: float
    fits: bool


def generate_layout(scene: Scene, members, resolution: int, padding: int, chunk_faces: int | None = None,
                    half_grid_faces: int | None = None) -> Atlas:
    """One xatlas atlas over these parts (one chart set per source primitive),
    charted in chunks of ``chunk_faces`` and packed on a grid half as fine up to ``half_grid_faces``
    (defaults ``CHUNK_FACES``, ``HALF_GRID_FACES``; benchmarks/components.py measures both against 0).

    The charts fill the square (``fill``).
    """
    import xatlas

    atlas = xatlas.Atlas()
    keys, pieces = [], []  # pieces: per source key, (used vertices, faces) of each chunk given to xatlas
    # xatlas tests edge lengths and areas against absolute epsilons: at scan scale
    # (igea is 7 cm across, its triangles ~1e-8 m^2) it drops most faces as
    # degenerate.  One common scale for every part keeps relative chart sizes.
    scale = 1000.0 / scene.diagonal
    for i in members:
        part = scene.parts[i]
        key = source_key(part)
        if key in keys:
            continue
        keys.append(key)
        faces = source_faces(scene, part)
        world = scene.vertices[part.vertex_offset: part.vertex_offset + part.vertex_count]
        position = ((world - scene.bounds[0]) * scale).astype(np.float32)
        chunks = []
        for ids in compact_chunks(position, faces, chunk_faces or CHUNK_FACES):
            used, local = np.unique(faces[ids], return_inverse=True)
            atlas.add_mesh(position[used], local.reshape(-1, 3).astype(np.uint32))
            chunks.append((used, ids))
        pieces.append(chunks)
    chart_options = xatlas.ChartOptions()
    pack_options = xatlas.PackOptions()
    # Few charts pack as well on a grid half as fine, 3-6x faster: the truck at 2048^2 0.80 -> 0.14 s, the texels
    # a bake samples within 4% either way on five assets (benchmarks/components.py); a scan's thousands of
    # small charts would lose 7% (igea), so only small meshes are packed so.
    faces = sum(len(ids) for chunks in pieces for _, ids in chunks)
    limit = HALF_GRID_FACES if half_grid_faces is None else half_grid_faces
    grid = resolution // 2 if resolution >= 2048 and faces <= limit else resolution
    pack_options.resolution = int(grid)
    pack_options.padding = int(np.ceil(padding * grid / resolution))
    pack_options.bilinear = True
    atlas.generate(chart_options, pack_options)
    packed, side = fill(atlas, grid, pack_options.padding)
    made = {}
    m = 0
    for key, chunks in zip(keys, pieces):
        uvs, vmaps = [], []
        faces = np.empty((sum(len(ids) for _, ids in chunks), 3), np.int64)
        offset = 0
        for used, ids in chunks:
            vmap, chunk_faces, uv = packed[m]
            m += 1
            faces[ids] = chunk_faces + offset  # back in the part's own face order
            uvs.append(uv / max(side, grid))
            vmaps.append(used[vmap])
            offset += len(uv)
        uv = np.concatenate(uvs).astype(np.float32).astype(np.float64)  # the numbers the file will hold: a
        # re-bake of the output reads them back, and must bake what this bake baked (float64 texels differed)
        made[key] = PartLayout(uv, faces, np.concatenate(vmaps), uv[faces], np.arange(len(faces)))
    return Atlas(made, pack_options.padding * resolution / max(side, grid), side * resolution / grid, side <= grid)


FILL_SLACK = 0.03  # a packed atlas may leave this share of the side asked for unused
FILL_TRIES = 4     # repacks to reach it


def fill(atlas, grid: int, padding: int):
    """([(vmap, faces, uv in texels)] per mesh, side in texels): the charts of a generated ``atlas`` packed
    ``padding`` texels apart at the one texel density that fills a ``grid``^2 square (the side within
    ``FILL_SLACK``).

    xatlas estimates a density from the charts' area, which misses the fixed padding around every chart:
    the truck at 1024^2 packs into 1324^2.  Its charts are packed again (as UV meshes: the charting is
    kept) at densities found by the secant method on the packed side, which grows near linearly with the
    density.  Where no density fits (charts so many that their padding alone overflows the square), the
    smallest pack is returned; its side says by how much it overflows.
    """
    import xatlas

    meshes = [tuple(np.asarray(x) for x in atlas[m]) for m in range(atlas.mesh_count)]
    texels = [(uv * np.array([atlas.width, atlas.height])).astype(np.float32) for _, _, uv in meshes]
    topology = [(vmap.astype(np.int64), faces.astype(np.int64)) for vmap, faces, _ in meshes]

    def pack(density):
        again = xatlas.Atlas()
        for (_, faces), uv in zip(topology, texels):
            again.add_uv_mesh(uv, faces.astype(np.uint32))
        options = xatlas.PackOptions()
        options.padding, options.bilinear, options.texels_per_unit = padding, True, float(density)
        again.generate(xatlas.ChartOptions(), options)
        size = np.array([again.width, again.height])
        out = []
        for m, ((vmap_a, faces_a), uv) in enumerate(zip(topology, texels)):
            vmap, _, packed = again[m]
            new = moved(uv.astype(np.float64), np.asarray(vmap, np.int64), np.asarray(packed) * size)
            if new is None:
                return None, 0
            out.append((vmap_a, faces_a, new))
        return out, extent(out, size)

    first = [(vmap, faces, uv.astype(np.float64)) for (vmap, faces), uv in zip(topology, texels)]
    if max(atlas.width, atlas.height) == 0:  # xatlas charted nothing (every face degenerate at its scale)
        return [(vmap, faces, np.zeros_like(uv)) for vmap, faces, uv in first], 0  # (its UVs are 0 / 0)
    tried = [(1.0, extent(first, (atlas.width, atlas.height)), first)]
    if grid * (1 - FILL_SLACK) <= tried[0][1] <= grid:
        return first, tried[0][1]  # xatlas's own pack already fills the square
    aim = grid * (1 - FILL_SLACK / 2)
    density = grid / tried[0][1]
    for _ in range(FILL_TRIES):
        found, side = pack(density)
        if found is None:
            break  # xatlas moved a vertex apart from its chart: keep what was packed before
        tried.append((density, side, found))
        if grid * (1 - FILL_SLACK) <= side <= grid or (side > grid and side >= 0.99 * tried[-2][1]):
            break  # filled, or at the padding's floor (a smaller density packs no smaller)
        (d0, s0, _), (d1, s1, _) = sorted(tried[-2:])
        slope = (s1 - s0) / (d1 - d0) if d1 > d0 else 0.0
        guess = density + (aim - side) / slope if slope > 0 else density * aim / side
        density = guess if guess > 0 else density / 4  # near the padding's floor the side hardly moves
    fitting = [t for t in tried if t[1] <= grid]
    best = max(fitting, key=lambda t: t[1]) if fitting else min(tried, key=lambda t: t[1])
    return best[2], best[1]


def extent(packed, size) -> int:
    """A pack's side in texels: xatlas's width and height, or farther where a chart lies beyond them (a
    repack of UV meshes can leave charts up to 5% past the size it reports: the kit's tractor)."""
    far = max((float(np.max(uv)) for _, _, uv in packed if len(uv)), default=0.0)
    return int(max(np.max(size), np.ceil(far - 1e-6)))


HALF_GRID_FACES = 32768  # at most this many faces in an atlas: packed on a grid half as fine (generate_layout)
CHUNK_FACES = 8192  # xatlas's charting grows faster than linearly: igea (269k) took 171 s whole, 27 s in 64 chunks


def compact_chunks(position: np.ndarray, faces: np.ndarray, leaf: int) -> list[np.ndarray]:
    """Face indices in spatially compact chunks of at most ``leaf`` faces: the centroids split at the median
    of their longest axis, recursively.  Each chunk is charted on its own (its cut is a chart seam; the
    padding covers seams as any other)."""
    if len(faces) <= leaf:
        return [np.arange(len(faces))]
    centroid = position[faces].mean(axis=1)
    out, todo = [], [np.arange(len(faces))]
    while todo:
        ids = todo.pop()
        if len(ids) <= leaf:
            out.append(ids)
            continue
        c = centroid[ids]
        axis = int(np.argmax(np.ptp(c, axis=0)))
        order = ids[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        todo += [order[half:], order[:half]]
    return out


def moved(uv: np.ndarray, vmap: np.ndarray, packed: np.ndarray) -> np.ndarray | None:
    """Where a repack of a UV mesh put each of its vertices ``uv``, from the packed vertices ``packed``
    and the input vertex each came from (``vmap``), or None where the repack broke a vertex apart.

    xatlas welds vertices at one UV and returns the faces chart by chart, so its faces are not ours; the
    charts only move, so a welded vertex goes where its twin went."""
    new = np.full_like(uv, np.nan)
    new[vmap] = packed
    if np.abs(new[vmap] - packed).max(initial=0) > 1e-3:
        return None  # one vertex in two places
    lost = np.isnan(new[:, 0])
    if lost.any():
        _, twin = np.unique(uv, axis=0, return_inverse=True)
        twin = twin.ravel()
        kept = np.full(twin.max() + 1, -1)
        kept[twin[~lost]] = np.nonzero(~lost)[0]
        if (kept[twin[lost]] < 0).any():
            return None
        new[lost] = new[kept[twin[lost]]]
    return new


def holding(side: float) -> int:
    """The power-of-two size that holds a pack of this side (with the repacking's slack)."""
    return 1 << int(np.ceil(np.log2(side / (1 - FILL_SLACK))))
