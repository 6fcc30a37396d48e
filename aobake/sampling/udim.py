"""UDIM tiles: a UV set whose charts sit in integer tiles, one image per tile (Mari's convention, as Blender,
Substance, Marmoset and Houdini bake them).

Tile ``1001 + u + 10 v`` holds the UVs u in [u, u + 1), v in [v, v + 1) counted up the image (u in 0..9,
v from 0), as the DCC tools count them; in glTF's convention (v down, the one aobake keeps) that row is
v_gltf in (-v, 1 - v].  A set is UDIM when every triangle lies in one tile (none across a border, none left
of u = 0, right of u = 10 or above the first row's top) and some triangle lies outside tile 1001; a material
wholly in 1001 is an ordinary layout.

A tiled AO image is baked as one strip of its occupied tiles side by side (``strip_uv``): every stage reads
it as one image (rasterising, seams), and it is dilated tile by tile and written as one file per tile.
"""

from __future__ import annotations

import numpy as np

TILE_SLACK = 1e-4  # UV units a triangle may poke out of its tile (rounding); the layout's own slack
MAX_TILES = 100     # 1001..1100: ten rows of ten


def triangle_tiles(tri: np.ndarray) -> np.ndarray | None:
    """(F,) the UDIM tile of each triangle of raw UVs ``tri`` (F, 3, 2), or None where some triangle crosses
    a tile border or lies outside the UDIM range (u in [0, 10), rows from v = 1 down, in glTF's v)."""
    if not len(tri) or not np.isfinite(tri).all():
        return None
    low = np.floor(tri.min(axis=1) + TILE_SLACK)
    if (tri.max(axis=1) > low + 1 + TILE_SLACK).any():
        return None
    u, row = low[:, 0].astype(np.int64), -low[:, 1].astype(np.int64)  # glTF's v in [0, 1]: row 0
    if u.min() < 0 or u.max() > 9 or row.min() < 0 or row.max() * 10 + 9 >= MAX_TILES:
        return None
    return 1001 + u + 10 * row


def is_udim(tiles: np.ndarray | None) -> bool:
    return tiles is not None and bool((tiles != 1001).any())


def strip_uv(tri: np.ndarray, tiles: np.ndarray, order: tuple[int, ...]) -> np.ndarray:
    """``tri`` (F, 3, 2) moved into the strip of the tiles ``order`` side by side: [0, 1]^2 overall, tile k's
    unit square at u in [k / T, (k + 1) / T)."""
    slot = np.searchsorted(np.asarray(order), tiles)
    u0 = (tiles - 1001) % 10
    v0 = -((tiles - 1001) // 10)
    local = tri - np.stack([u0, v0], axis=1)[:, None, :].astype(np.float64)
    local[..., 0] = (local[..., 0] + slot[:, None]) / len(order)
    return local


def tile_label(udim: int, pattern: str) -> str:
    """``1001`` (pattern "mari"), or ``u1_v1`` ("mudbox": Mudbox's 1-based u and v)."""
    if pattern == "mudbox":
        return f"u{(udim - 1001) % 10 + 1}_v{(udim - 1001) // 10 + 1}"
    return str(udim)


def tile_name(stem: str, udim: int, pattern: str) -> str:
    """A tile's file stem: ``stem.1001`` or ``stem_u1_v1``; ``tile_name(stem, None, ...)``: the token form
    a UDIM-aware reader resolves (``stem.<UDIM>``, ``stem_<UVTILE>``)."""
    if udim is None:
        return f"{stem}.<UDIM>" if pattern == "mari" else f"{stem}_<UVTILE>"
    return f"{stem}.{udim}" if pattern == "mari" else f"{stem}_{tile_label(udim, pattern)}"


def tile_slices(width: int, tiles: tuple[int, ...]):
    """(udim, column slice) of each tile of a strip ``width`` texels wide."""
    side = width // len(tiles)
    return [(udim, slice(k * side, (k + 1) * side)) for k, udim in enumerate(tiles)]
