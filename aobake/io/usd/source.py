"""The frozen types a USD input leaves for the USD writer: where each glTF mesh and primitive of the document
read from the stage came from (``UsdSource``, ``UsdMesh``, ``UsdPrimitive``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class UsdPrimitive:
    """One glTF primitive of a USD mesh: a material's faces.

    corners:        (c,) int64 the mesh's face-vertex (corner) numbers this primitive's faces hold.
    corner_vertex:  (c,) int64 the primitive's vertex each of those corners became.
    triangles:      (T, 3) int64 the corner numbers of the primitive's triangles, in the glTF primitive's
                    order and winding.
    vertex_point:   (n,) int64 the mesh point each of the primitive's vertices came from.
    material:       the bound material's prim path, or None.
    subset:         the GeomSubset's path, or None for the faces of no subset.
    """

    corners: np.ndarray
    corner_vertex: np.ndarray
    triangles: np.ndarray
    vertex_point: np.ndarray
    material: str | None
    subset: str | None


@dataclass(frozen=True)
class UsdMesh:
    """One ``UsdGeom.Mesh`` as the stage composed it (one glTF mesh and node of the document).

    path:          the composed prim path (an instance proxy's, under an instanceable prim).
    corners:       its face-vertex count (the length of a faceVarying primvar).
    points:        its point count (the length of a vertex primvar).
    primitives:    its glTF primitives, in order.
    uv_names:      the primvar each TEXCOORD_n came from.
    per_point:     every point became vertices of one normal and one UV per set: AO can be written with
                   vertex interpolation.
    instance_root: the instanceable prim above it, whose instancing a layer that writes on it turns off.
    instancer:     the PointInstancer that expands it (a USD layer can't carry per-instance AO), or None.
    subdivision:   its subdivisionScheme ("none" for a polygon mesh).
    skinned:       it carries a UsdSkel binding (baked at its bind pose).
    world:         (4, 4) its point-to-scene transform (glTF column-vector convention, metres, +Y up).
    """

    path: str
    corners: int
    points: int
    primitives: tuple[UsdPrimitive, ...]
    uv_names: tuple[str, ...]
    per_point: bool
    instance_root: str | None
    instancer: str | None
    subdivision: str
    skinned: bool
    world: np.ndarray


@dataclass(frozen=True)
class UsdSource:
    """What the USD writer needs to know of a USD input: its meshes (indexed by glTF mesh), the stage's units,
    the variant selections it was composed with, and what the reader noticed, in words."""

    path: Path
    meshes: tuple[UsdMesh, ...]
    up_axis: str
    meters_per_unit: float
    variants: tuple[tuple[str, str, str], ...]  # (prim path, variant set, selection)
    asked_variants: tuple[tuple[str, str], ...] = ()
    notes: tuple[str, ...] = ()
    prims: int = 0  # composed prims walked
    default_prim: str | None = None

    def part_label(self, mesh: int, primitive: int) -> str:
        """A readable name of a glTF primitive of the document: its mesh prim, and its subset or material."""
        record = self.meshes[mesh].primitives[primitive]
        where = f"subset {record.subset.rsplit('/', 1)[-1]}" if record.subset else \
            f"material {record.material}" if record.material else "no material"
        return f"{self.meshes[mesh].path} ({where})"

    def describe(self) -> dict:
        """For ``aobake info``: units, variants, the meshes and what became of them."""
        return {"up_axis": self.up_axis, "meters_per_unit": self.meters_per_unit, "prims": self.prims,
                "default_prim": self.default_prim,
                "variants": [{"prim": p, "set": s, "selection": v} for p, s, v in self.variants],
                "meshes": [{"path": m.path, "points": m.points, "faces_corners": m.corners,
                            "uv_sets": list(m.uv_names), "subdivision": m.subdivision, "skinned": m.skinned,
                            "instanced": m.instance_root or m.instancer,
                            "materials": sorted({p.material or "(none)" for p in m.primitives})}
                           for m in self.meshes]}


def mesh_notes(meshes) -> list[str]:
    """What the bake makes of subdivision surfaces and skinned meshes, in words (for info and the report)."""
    notes = []
    for scheme in sorted({m.subdivision for m in meshes} - {"none"}):
        these = [m.path for m in meshes if m.subdivision == scheme]
        notes.append(f"{len(these)} mesh(es) are {scheme} subdivision surfaces (e.g. {these[0]}): baked at their "
                     f"control cage, with normals from the cage's faces (USD ignores a subdivision mesh's authored "
                     f"normals); subdivide them first for the limit surface's AO")
    skinned = [m.path for m in meshes if m.skinned]
    if skinned:
        notes.append(f"{len(skinned)} skinned mesh(es) (e.g. {skinned[0]}): baked at their bind pose (the points as "
                     f"authored; no animation applied)")
    return notes
