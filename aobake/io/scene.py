"""The world-space triangle ``Scene`` every stage reads, and its source ``Part``s.

Conventions (owned here): float64 world coordinates in the file's units; triangles wound
counter-clockwise seen from outside after any negative-scale flip; normals unit length or NaN where the
file gave none.
"""

from __future__ import annotations

from functools import cached_property
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aobake.core.jit import njit, prange, use_kernel
from aobake.geometry.bounds import row_bounds
from aobake.io.gltf import Document


@dataclass(frozen=True)
class Part:
    """One source piece of the scene: a glTF primitive under one node, or a mesh file's object.

    node, mesh, primitive: glTF indices (None for non-glTF input).
    name:          a readable label ("node 'wheel' / mesh 1 prim 0").
    vertex_offset: first world vertex of this part in ``Scene.vertices``.
    vertex_count:  the source primitive's vertex count (world vertices are 1:1).
    face_offset, face_count: its triangles in ``Scene.faces``.
    double_sided:  the glTF material says doubleSided.
    texcoords:     how many TEXCOORD_n sets the source has.
    flipped:       the world transform has negative determinant (winding flipped).
    material:      glTF material index (None: no material, or non-glTF input).
    alpha_mode:    the material's alphaMode: "OPAQUE", "MASK" or "BLEND".
    unlit:         the material uses KHR_materials_unlit (it ignores occlusion).
    """

    node: int | None
    mesh: int | None
    primitive: int | None
    name: str
    vertex_offset: int
    vertex_count: int
    face_offset: int
    face_count: int
    double_sided: bool = False
    texcoords: int = 0
    flipped: bool = False
    material: int | None = None
    alpha_mode: str = "OPAQUE"
    unlit: bool = False


@dataclass(frozen=True)
class Scene:
    """All triangles in world space.

    vertices:  (V, 3) float64 world positions.
    normals:   (V, 3) float64 unit shading normals; NaN rows where the source had none.
    faces:     (F, 3) int64 indices into vertices.
    parts:     the source pieces, in order; part i owns a contiguous vertex range.
    source:    the input path.
    format:    "gltf", "glb", "fbx", "usd", "obj", "ply", "stl" or "off".
    document:  the parsed glTF document (None for other formats; FBX and USD are read into one).
    warnings:  what the loader skipped or repaired, in words.
    uv0:       (V, 2) float64 first UV set of non-glTF input in glTF's convention
               (v down), NaN rows where a part has none; None if no part has UVs.
               glTF UV sets are read from ``document`` (``part_texcoords``).
    usd:       a USD input's ``io.usd.UsdSource``: where each glTF mesh came from in the composed stage
               (for the USD writer); None for other formats.
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    parts: tuple[Part, ...]
    source: Path
    format: str
    document: Document | None = None
    warnings: tuple[str, ...] = ()
    uv0: np.ndarray | None = None
    usd: object | None = None

    def __post_init__(self) -> None:
        v, n, f = self.vertices, self.normals, self.faces
        if v.ndim != 2 or v.shape[1] != 3 or n.shape != v.shape:
            raise ValueError("vertices and normals must be (V, 3)")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError("faces must be (F, 3)")
        for arr in (v, n, f) + ((self.uv0,) if self.uv0 is not None else ()):
            arr.setflags(write=False)

    @cached_property
    def used(self) -> np.ndarray:
        """(V,) bool: the vertices some triangle uses (read-only; a mask, since numpy 2.4's plain np.unique
        of ints is a hash table 100x slower than a sort on a million distinct values)."""
        mask = np.zeros(len(self.vertices), bool)
        mask[self.faces.ravel()] = True
        mask.setflags(write=False)
        return mask

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner over the vertices used by triangles."""
        used = self.vertices[self.used] if len(self.faces) else self.vertices
        out = row_bounds(used)
        out.setflags(write=False)
        return out

    def occluder_faces(self, blend_occludes: bool = False, exclude: tuple[int, ...] = ()) -> np.ndarray:
        """The triangles that occlude: all but those of alpha-blended parts (unless ``blend_occludes``)
        and of the parts listed in ``exclude``."""
        drop = [i for i, p in enumerate(self.parts) if (p.alpha_mode == "BLEND" and not blend_occludes)
                or i in exclude]
        if not drop:
            return self.faces
        keep = np.ones(len(self.faces), bool)
        for i in drop:
            p = self.parts[i]
            keep[p.face_offset: p.face_offset + p.face_count] = False
        return self.faces[keep]

    def part_faces(self, part: Part) -> np.ndarray:
        """A part's triangles as indices into its own vertices, wound as in the world scene."""
        return self.faces[part.face_offset: part.face_offset + part.face_count] - part.vertex_offset

    def part_texcoords(self, part: Part, k: int) -> np.ndarray | None:
        """A part's TEXCOORD_k as (n, 2) float64 (glTF convention), or None if it has none."""
        if k >= part.texcoords:
            return None
        if self.document is not None:
            prim = self.document.gltf.meshes[part.mesh].primitives[part.primitive]
            return self.document.accessor(getattr(prim.attributes, f"TEXCOORD_{k}")).astype(np.float64)[:, :2]
        if self.uv0 is None or k != 0:
            return None
        return self.uv0[part.vertex_offset: part.vertex_offset + part.vertex_count]

    def face_cross(self) -> np.ndarray:
        """(F, 3) cross products of each triangle's edges: outward normal times twice its area (read-only,
        computed once)."""
        return self._face_cross

    @cached_property
    def _face_cross(self) -> np.ndarray:
        if not use_kernel(len(self.faces)):  # no kernel: numba's start-up costs more than np.cross here
            v = self.vertices
            a = v[self.faces[:, 0]]
            out = np.cross(v[self.faces[:, 1]] - a, v[self.faces[:, 2]] - a)
        else:
            out = np.empty((len(self.faces), 3))
            _cross_kernel(self.vertices, self.faces, out)  # np.cross's arithmetic, without its 5 temporaries
        out.setflags(write=False)
        return out

    @property
    def diagonal(self) -> float:
        lo, hi = self.bounds
        return float(np.linalg.norm(hi - lo))


@njit(cache=True, parallel=True)
def _cross_kernel(v, f, out):
    """out[t] = (v[f[t, 1]] - v[f[t, 0]]) x (v[f[t, 2]] - v[f[t, 0]])."""
    for t in prange(len(f)):
        a, b, c = f[t, 0], f[t, 1], f[t, 2]
        e0x, e0y, e0z = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        e1x, e1y, e1z = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        out[t, 0] = e0y * e1z - e0z * e1y
        out[t, 1] = e0z * e1x - e0x * e1z
        out[t, 2] = e0x * e1y - e0y * e1x
