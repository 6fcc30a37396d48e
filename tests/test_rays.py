"""Embree scenes (aobake.geometry.rays): the triangles put in through Embree's C API answer every ray as
embreex's own element-by-element copy does, and the object layout that path relies on is checked."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from aobake.geometry import rays


def _rays(mesh, n=20000, seed=3):
    rng = np.random.default_rng(seed)
    origins = mesh.vertices[rng.integers(0, len(mesh.vertices), n)] + rng.normal(size=(n, 3)) * 0.3
    directions = rng.normal(size=(n, 3))
    return origins, directions / np.linalg.norm(directions, axis=1, keepdims=True)


def _cast(scene, center, origins, directions):
    res = scene.run(np.ascontiguousarray(origins - center, np.float32),
                    np.ascontiguousarray(directions, np.float32), output=1)
    return res["primID"], res["u"], res["v"], np.where(res["primID"] >= 0, res["tfar"], np.inf)


def test_c_api_scene_answers_as_embreex_copy(monkeypatch):
    mesh = trimesh.creation.icosphere(subdivisions=4)
    mesh = trimesh.util.concatenate([mesh, mesh.copy().apply_translation([1.5, 0.2, 0.0])])
    origins, directions = _rays(mesh)
    rays._LAST.clear()
    fast = _cast(*rays.embree_scene(mesh.vertices, mesh.faces), origins, directions)
    assert rays._library() is not None, "Embree's library was not found in this process"
    monkeypatch.setattr(rays, "_attach", lambda *args: False)  # embreex's TriangleMesh
    rays._LAST.clear()
    slow = _cast(*rays.embree_scene(mesh.vertices, mesh.faces), origins, directions)
    rays._LAST.clear()
    assert (fast[0] >= 0).mean() > 0.2
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a, b)


def test_layout_check_refuses_a_committed_scene():
    from embreex import rtcore_scene

    scene = rtcore_scene.EmbreeScene()
    assert rays._scene_handle(scene) is not None
    scene.is_committed = 1  # a scene already built can take no more geometry
    assert rays._scene_handle(scene) is None
    assert scene.is_committed == 1


def test_layout_check_refuses_another_object():
    class Lookalike:
        is_committed = 0

    assert rays._scene_handle(Lookalike()) is None


@pytest.mark.parametrize("faces", [np.zeros((0, 3), np.int64), np.array([[0, 1, 2]])])
def test_tiny_scenes(faces):
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    rays._LAST.clear()
    scene, center = rays.embree_scene(vertices, faces)
    face, *_ = _cast(scene, center, np.array([[0.2, 0.2, 1.0]]), np.array([[0.0, 0, -1]]))
    rays._LAST.clear()
    assert face[0] == (0 if len(faces) else -1)


@pytest.mark.parametrize("count", [16, 64, 12])  # stratified (squares) and plain random
def test_keyed_rays_are_the_three_steps_bit_for_bit(count):
    """``raytrace.keyed_rays`` (one compiled pass) draws the directions and origins that ``point_uniforms``,
    ``cosine_directions`` and the repeated starts moved ``near`` along them give, to the bit."""
    from aobake.estimators import raytrace

    rng = np.random.default_rng(3)
    normals = rng.normal(size=(500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[:50] = [1.0, 0.0, 0.0]  # (the other frame axis)
    keys = rng.integers(0, 1 << 60, 500)
    starts = rng.normal(size=(500, 3)).astype(np.float32)
    near = np.float32(3.7e-7)
    dirs, origins = raytrace.keyed_rays(keys, 5, normals, count, starts, near)
    uniforms = raytrace.point_uniforms(keys, count, 5)
    expected = raytrace.cosine_directions(normals, count, None, np.float32, uniforms).reshape(-1, 3)
    moved = np.repeat(starts, count, axis=0)
    moved += expected * near
    assert dirs.dtype == origins.dtype == np.float32
    assert np.array_equal(dirs, expected) and np.array_equal(origins, moved)
