"""Our MikkTSpace (sampling/tangents.py) against the reference: tools/mikktspace, the npm build of
mikktspace.c (Don McCurdy's WASM), run by node on the same unindexed triangles."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from aobake.io.load import load_scene
from aobake.sampling.layout import source_faces
from aobake.sampling.tangents import corner_tangents, mikk_tangents, tangent_space
from aobake.sampling.vertices import vertex_samples

from conftest import MIKKTSPACE, asset, ensure_mikktspace, node_for


def reference(tmp_path, positions, normals, uv) -> np.ndarray:
    """(3F, 4) the reference's tangents of the unindexed corners (its own sign: w not negated)."""
    node = node_for(ensure_mikktspace(), "the MikkTSpace reference")
    data = np.concatenate([np.asarray(a, np.float32).ravel() for a in (positions, normals, uv)])
    (tmp_path / "in.bin").write_bytes(data.tobytes())
    subprocess.run([node, str(MIKKTSPACE / "tangents.cjs"), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")],
                   check=True, timeout=120)
    return np.fromfile(tmp_path / "out.bin", np.float32).reshape(-1, 4).astype(np.float64)


@pytest.mark.parametrize("name", ["Duck.glb", "WaterBottle/PF_WaterBottle_MR.gltf", "spot/spot_triangulated.obj"])
def test_tangents_agree_with_the_reference(tmp_path, name):
    scene = load_scene(asset(name))
    normals = vertex_samples(scene).normals
    for part in scene.parts:
        uv = scene.part_texcoords(part, 0)
        rows = slice(part.vertex_offset, part.vertex_offset + part.vertex_count)
        faces = source_faces(scene, part)
        # float32 inputs, as the reference reads them (its welding compares exact values)
        p, n, t = (np.asarray(a, np.float32).astype(np.float64) for a in (scene.vertices[rows], normals[rows], uv))
        ours = mikk_tangents(p, n, t, faces).reshape(-1, 4)
        ref = reference(tmp_path, p[faces].reshape(-1, 3), n[faces].reshape(-1, 3), t[faces].reshape(-1, 2))
        tri = t[faces]
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        mapped = np.repeat(np.abs(area) > 1e-12, 3)  # zero-area UV triangles hold no texel of a map
        cos = np.einsum("ni,ni->n", ours[:, :3], ref[:, :3]) / np.linalg.norm(ref[:, :3], axis=1)
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))[mapped]
        print(name, part.name, f"mean {np.mean(angle):.4f} p99 {np.percentile(angle, 99):.4f} max {angle.max():.2f}")
        assert np.mean(angle) < 0.1, (part.name, np.mean(angle))
        assert np.percentile(angle, 99) < 0.5, (part.name, np.percentile(angle, 99))
        assert (ours[mapped, 3] == -ref[mapped, 3]).all()  # glTF's sign: the reference's negated (three.js)


def test_mirrored_triangle_flips_the_sign():
    p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    n = np.tile([0.0, 0, 1], (3, 1))
    faces = np.array([[0, 1, 2]])
    plain = mikk_tangents(p, n, np.array([[0.0, 0], [1, 0], [0, 1]]), faces)[0]
    mirrored = mikk_tangents(p, n, np.array([[1.0, 0], [0, 0], [1, 1]]), faces)[0]  # u runs the other way
    assert np.allclose(plain[:, :3], [1, 0, 0]) and (plain[:, 3] == -1).all()  # v down: bitangent -y, up the image
    assert np.allclose(mirrored[:, :3], [-1, 0, 0]) and (mirrored[:, 3] == 1).all()


def test_tangent_space_of_the_frame_itself():
    n = np.array([[0.0, 0, 1]])
    t = np.array([[1.0, 0, 0, -1]])
    b = np.cross(n, t[:, :3]) * -1  # glTF: bitangent = w cross(n, t)
    for vector, expected in ((t[:, :3], [1, 0, 0]), (b, [0, 1, 0]), (n, [0, 0, 1])):
        assert np.allclose(tangent_space(vector, n, t), [expected])


def test_a_files_own_tangents_are_kept_on_its_uvs(tmp_path):
    from aobake.core.settings import BakeSettings
    from aobake.sampling.texels import texel_samples
    from aobake.sampling.uv import plan_uvs

    from conftest import write_gltf

    quad = dict(vertices=[[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], faces=[[0, 2, 1], [0, 3, 2]],
                normals=[[0, 1, 0]] * 4, uv=[[0, 0], [1, 0], [1, 1], [0, 1]])
    write_gltf(tmp_path / "own.glb", [dict(quad, tangents=[[0, 0, 1, 1]] * 4)])
    write_gltf(tmp_path / "mikk.glb", [quad])
    found = {}
    for name in ("own", "mikk"):
        scene = load_scene(tmp_path / f"{name}.glb")
        settings = BakeSettings(texture=16, maps=("ao", "bent-normal"))
        texels = texel_samples(scene, plan_uvs(scene, settings), vertex_samples(scene).normals, 1, True)
        found[name] = texels.tangents
    assert np.allclose(found["own"], [0, 0, 1, 1])  # the file's, as written
    scene = load_scene(tmp_path / "own.glb")
    part, layout = scene.parts[0], plan_uvs(scene, settings).layouts[0]
    other = corner_tangents(scene, part, layout, vertex_samples(scene).normals, 1)  # a set they don't go with
    assert np.allclose(other.reshape(-1, 4)[:, :3], [1, 0, 0])
    # MikkTSpace's: along +u (+x); v runs along +z, so up the image is -z = w cross(+y, +x): w = +1
    assert np.allclose(found["mikk"][:, :3], [1, 0, 0]) and (found["mikk"][:, 3] == 1).all()
