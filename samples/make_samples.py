"""Build the example scenes in samples/ (run: python samples/make_samples.py).

crate_high.glb / crate_low.glb: a high-to-low pair.  The high-poly crate is a core with a raised frame
round every face and a bolt in each frame corner, as separate, touching parts (the way sculpts and CAD
kits arrive); the low-poly crate is one box over the frames, tessellated to edges of 0.2 with hard edges, for
``aobake bake samples/crate_low.glb crate_ao.glb --high samples/crate_high.glb --texture 512``.

blocks.glb: a floor with a wall, a box against the wall and an arch: corners,
creases and a gap under a ceiling, so AO has something to show.  Several
nodes with transforms.  Boxes are tessellated (edges of at most 0.2) with
flat normals, so vertex AO has vertices to live on.
"""

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


def tessellated(mesh: trimesh.Trimesh, edge: float = 0.2) -> trimesh.Trimesh:
    """Split at hard edges (by normal), subdivide to ``edge``, flat normals per side."""
    mesh = mesh.copy()
    mesh.unmerge_vertices()
    v, f, index = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=edge, return_index=True)
    normals = mesh.face_normals[index]
    vn = np.zeros_like(v)
    vn[f.ravel()] = np.repeat(normals, 3, axis=0)
    out = trimesh.Trimesh(v, f, vertex_normals=vn, process=False)
    out.merge_vertices(merge_norm=False, merge_tex=True)
    return out


def box(extents) -> trimesh.Trimesh:
    return tessellated(trimesh.creation.box(extents=extents))


def build() -> trimesh.Scene:
    scene = trimesh.Scene()
    floor = box((4.0, 0.1, 4.0))
    wall = box((4.0, 2.0, 0.1))
    crate = box((0.8, 0.8, 0.8))
    pillar = trimesh.creation.cylinder(radius=0.15, height=1.2, sections=24)
    pillar = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(pillar.vertices, pillar.faces, 0.2))
    slab = box((1.2, 0.1, 0.6))
    scene.add_geometry(floor, node_name="floor", geom_name="floor",
                       transform=trimesh.transformations.translation_matrix((0, -0.05, 0)))
    scene.add_geometry(wall, node_name="wall", geom_name="wall",
                       transform=trimesh.transformations.translation_matrix((0, 1.0, -1.95)))
    turn = trimesh.transformations.rotation_matrix(np.radians(20), (0, 1, 0))
    scene.add_geometry(crate, node_name="crate", geom_name="crate",
                       transform=trimesh.transformations.translation_matrix((-1.0, 0.4, -1.4)) @ turn)
    upright = trimesh.transformations.rotation_matrix(np.radians(90), (1, 0, 0))
    for i, x in enumerate((0.6, 1.6)):
        scene.add_geometry(pillar, node_name=f"pillar{i}", geom_name="pillar",
                           transform=trimesh.transformations.translation_matrix((x, 0.6, 0.5)) @ upright)
    scene.add_geometry(slab, node_name="lintel", geom_name="lintel",
                       transform=trimesh.transformations.translation_matrix((1.1, 1.25, 0.5)))
    return scene


FRAME, RAISE = 0.08, 0.03  # the crate's frame: bar width and height above the core (a unit cube)


def crate_high() -> trimesh.Scene:
    scene = trimesh.Scene()
    scene.add_geometry(box((1.0, 1.0, 1.0)), node_name="core", geom_name="core")
    half = 0.5 + RAISE / 2
    for axis in range(3):
        for side in (-1.0, 1.0):
            for k, along in enumerate([a for a in range(3) if a != axis]):
                other = 3 - axis - along
                for end in (-1.0, 1.0):
                    extents = np.full(3, 1.0)
                    extents[axis], extents[other] = RAISE, FRAME
                    center = np.zeros(3)
                    center[axis], center[other] = side * half, end * (0.5 - FRAME / 2)
                    name = f"bar_{axis}{int(side > 0)}{k}{int(end > 0)}"
                    scene.add_geometry(box(tuple(extents)), node_name=name, geom_name=name,
                                       transform=trimesh.transformations.translation_matrix(center))
            for corner in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
                bolt = trimesh.creation.cylinder(radius=FRAME * 0.3, height=0.03, sections=16)
                to_axis = trimesh.geometry.align_vectors((0, 0, 1), np.eye(3)[axis])
                center = np.zeros(3)
                center[axis] = side * (0.5 + RAISE + 0.012)
                rest = [a for a in range(3) if a != axis]
                center[rest[0]], center[rest[1]] = (c * (0.5 - FRAME / 2) for c in corner)
                name = f"bolt_{axis}{int(side > 0)}{corner[0] + 1}{corner[1] + 1}"
                scene.add_geometry(bolt, node_name=name, geom_name=name,
                                   transform=trimesh.transformations.translation_matrix(center) @ to_axis)
    return scene


def crate_low() -> trimesh.Scene:
    scene = trimesh.Scene()
    size = 1.0 + 2 * RAISE
    scene.add_geometry(box((size, size, size)), node_name="crate", geom_name="crate")
    return scene


def main() -> None:
    scene = build()
    (HERE / "blocks.glb").write_bytes(scene.export(file_type="glb", include_normals=True))
    (HERE / "crate_high.glb").write_bytes(crate_high().export(file_type="glb", include_normals=True))
    (HERE / "crate_low.glb").write_bytes(crate_low().export(file_type="glb", include_normals=True))


if __name__ == "__main__":
    main()
