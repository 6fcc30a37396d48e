"""UDIM test assets, made from the shared assets by moving whole UV charts into other tiles (so every point
keeps its place within its tile, and a UDIM bake can be held texel for texel against the untiled one):

- ``materials_in_tiles``: each material of a multi-material asset moved to its own tile (material k to
  tile 1001 + k);
- ``charts_over_tiles``: one material's charts spread over tiles 1001, 1002 and 1011 (a row up), chart by
  chart (the connected pieces of its index graph: a glTF splits vertices at UV seams).

Run as a script to write them: ``python tests/udim_assets.py OUT_FOLDER``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pygltflib
import scipy.sparse
import scipy.sparse.csgraph

# tile -> the (du, dv) that moves a UV into it from 1001, in glTF's v (down): a row up is v - 1
OFFSETS = {1001: (0, 0), 1002: (1, 0), 1003: (2, 0), 1011: (0, -1), 1012: (1, -1)}


def _moved(source: Path, out: Path, tile_of_vertices) -> Path:
    """``source`` with every primitive's TEXCOORD_0 moved by ``tile_of_vertices(mesh, prim, uv, faces)``'s
    (n,) tile per vertex (a new accessor; the rest of the file as it was)."""
    from aobake.io.gltf import open_document
    from aobake.io.gltf_write import gltf_files

    doc = open_document(source)
    for m, mesh in enumerate(doc.gltf.meshes):
        for p, prim in enumerate(mesh.primitives):
            if prim.attributes.TEXCOORD_0 is None:
                continue
            uv = doc.accessor(prim.attributes.TEXCOORD_0).astype(np.float64)
            faces = doc.accessor(prim.indices).reshape(-1, 3).astype(np.int64)
            tiles = tile_of_vertices(m, prim, uv, faces)
            shift = np.array([OFFSETS[int(t)] for t in tiles], np.float64).reshape(-1, 2)
            prim.attributes.TEXCOORD_0 = doc.add_accessor((uv + shift).astype(np.float32))
    for path, data in gltf_files(doc, source, out, compress="none")[0].items():
        path.write_bytes(data)
    return out


def materials_in_tiles(source: Path, out: Path) -> Path:
    """Material k's UVs moved to tile 1001 + k (the tiles in OFFSETS, in order)."""
    tiles = list(OFFSETS)
    return _moved(source, out, lambda m, prim, uv, faces: np.full(len(uv), tiles[(prim.material or 0) % len(tiles)]))


def charts_over_tiles(source: Path, out: Path, tiles=(1001, 1002, 1011)) -> Path:
    """Each chart (connected piece) of the UVs moved to ``tiles[chart % len(tiles)]``."""
    def tile_of(m, prim, uv, faces):
        n = len(uv)
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        graph = scipy.sparse.coo_matrix((np.ones(len(edges)), edges.T), shape=(n, n))
        _, chart = scipy.sparse.csgraph.connected_components(graph, directed=False)
        return np.asarray(tiles)[chart % len(tiles)]
    return _moved(source, out, tile_of)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from conftest import ASSETS

    folder = Path(sys.argv[1])
    folder.mkdir(parents=True, exist_ok=True)
    materials_in_tiles(ASSETS / "backfacePicking.glb", folder / "backface_tiles.glb")
    charts_over_tiles(ASSETS / "WaterBottle" / "PF_WaterBottle_MR.gltf", folder / "bottle_udim.glb")
