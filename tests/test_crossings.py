"""The winding number of one large closed shell by ray crossings (aobake.fields.crossings): which meshes
qualify, the values against libigl's winding number, and that the field then builds no tree of its own."""

from __future__ import annotations

from pathlib import Path

import igl
import numpy as np
import pytest
import trimesh

from aobake.fields import crossings, exact as exact_module
from aobake.fields.crossings import CrossingWinding
from aobake.fields.exact import ExactSdf
from aobake.geometry.rays import embree_scene

ASSETS = Path(__file__).resolve().parents[2] / "shared" / "assets"


def closed_shell(faces, n):
    """``crossings.closed_shell`` by both of its paths (the kernel's and numpy's), which must agree."""
    faces = np.asarray(faces, np.int64)
    kernel = bool(crossings._closed_shell(faces, n))
    assert crossings._closed_shell_numpy(faces, n) == kernel
    assert crossings.closed_shell(faces, n) == kernel
    return kernel


def test_closed_shells_told_apart():
    box = trimesh.creation.box()
    assert closed_shell(box.faces, len(box.vertices))
    assert not closed_shell(box.faces[:-1], len(box.vertices))                # a hole
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not closed_shell(flipped, len(box.vertices))                       # one triangle wound the other way
    assert not closed_shell(np.concatenate([box.faces, box.faces + 8]), 16)   # two shells
    stacked = trimesh.Trimesh(np.concatenate([box.vertices, box.vertices + [0, 0, 1]]),
                              np.concatenate([box.faces, box.faces + 8]))     # welded: a wall of shared edges
    assert len(stacked.vertices) == 12 and not closed_shell(stacked.faces, len(stacked.vertices))
    assert not closed_shell(np.concatenate([box.faces, box.faces[:2]]), 8)    # a triangle twice
    sphere = trimesh.creation.icosphere(4)
    assert closed_shell(sphere.faces, len(sphere.vertices) + 5)               # unused vertices are no shell


def _winding_pair(mesh, center_offset=0.01):
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    center = (v.min(0) + v.max(0)) / 2 + center_offset
    ours = CrossingWinding(embree_scene(v, f), center, float(np.linalg.norm(v.max(0) - v.min(0))))
    tree = igl.FastWindingNumberBVH()
    tree.init(v - center, f)
    return v - center, f, ours, tree


def _off_surface(points, v, f):
    """Points farther from the surface than float32's resolution of the scene (1e-6 of its size): on it,
    the side is either (the distance is 0 to that precision)."""
    d2, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(points), v, f)
    return np.sqrt(d2) > 1e-6 * np.linalg.norm(v.max(0) - v.min(0))


def _probe_points(v, f, count, rng):
    """Points in the bounding box and points within a small distance of the surface, both sides."""
    lo, hi = v.min(0), v.max(0)
    box = rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (count, 3))
    tri = rng.integers(0, len(f), count)
    bary = rng.dirichlet(np.ones(3), count)
    on = np.einsum("nk,nkj->nj", bary, v[f[tri]])
    normal = np.cross(v[f[tri, 1]] - v[f[tri, 0]], v[f[tri, 2]] - v[f[tri, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    near = on + normal * rng.normal(0, 1e-3 * np.linalg.norm(hi - lo), (count, 1))
    return np.concatenate([box, near])


@pytest.mark.parametrize("name", ["torus", "fandisk", "cube lattice"])
def test_crossings_equal_libigls_winding_number(name):
    """Integer winding numbers equal libigl's (rounded), inside and out, in the box and a hair off the
    surface; the cube lattice's points lie on the axis-aligned grid of its vertices and edges."""
    rng = np.random.default_rng(3)
    if name == "torus":
        mesh = trimesh.creation.torus(1.0, 0.3, major_sections=64, minor_sections=32)
    elif name == "fandisk":
        mesh = trimesh.load(ASSETS / "fandisk.obj", process=False)
    else:
        mesh = trimesh.creation.box(extents=(2, 2, 2)).subdivide().subdivide().subdivide()
    assert closed_shell(mesh.faces, len(mesh.vertices))
    v, f, ours, tree = _winding_pair(mesh, center_offset=0.0 if name == "cube lattice" else 0.01)
    points = _probe_points(v, f, 20000, rng)
    if name == "cube lattice":
        points = np.concatenate([points, np.stack(np.meshgrid(*[np.linspace(-1.5, 1.5, 25)] * 3), -1).reshape(-1, 3)])
    w = ours.winding_number(points)
    reference = tree.winding_number(np.ascontiguousarray(points), 2.0)
    off = _off_surface(points, v, f)
    assert off.mean() > 0.95  # (the lattice puts a few on the cube)
    assert np.array_equal(np.abs(w[off]) > 0.5, np.abs(reference[off]) > 0.5)
    assert np.array_equal(w[off], np.round(reference[off]))
    assert set(np.unique(w[off])) <= {0.0, 1.0}


def test_a_self_intersecting_shell_counts_twice_where_it_overlaps():
    """One closed shell folded through itself: a point inside both lobes has w = 2 (libigl's answer), a
    crossing count a parity test would call outside."""
    sphere = trimesh.creation.icosphere(3)
    a = sphere.vertices.copy()
    # one shell: the sphere's upper half pushed down through the lower half's far side
    folded = a.copy()
    upper = folded[:, 2] > 0
    folded[upper, 2] -= 1.2 * (1 - np.abs(folded[upper, 0]) ** 2)
    mesh = trimesh.Trimesh(folded, sphere.faces, process=False)
    assert closed_shell(mesh.faces, len(mesh.vertices))
    v, f, ours, tree = _winding_pair(mesh)
    points = _probe_points(v, f, 20000, np.random.default_rng(5))
    reference = tree.winding_number(np.ascontiguousarray(points), 2.0)
    clear = (np.abs(reference - np.round(reference)) < 0.2) & _off_surface(points, v, f)
    assert (np.abs(np.round(reference[clear])) >= 2).any() or (np.round(reference[clear]) < 0).any()
    w = ours.winding_number(points)
    assert np.array_equal(w[clear], np.round(reference[clear]))


def test_the_field_signs_a_large_closed_shell_by_crossings_in_the_shared_scene(monkeypatch):
    """Over ``MIN_TRIANGLES`` a closed shell is signed by crossings in the very Embree scene of the mesh
    (no libigl tree: the spy), with the signs and distances libigl's tree gives; an open mesh and two
    shells keep libigl's tree."""
    torus = trimesh.creation.torus(1.0, 0.3, major_sections=48, minor_sections=24)
    monkeypatch.setattr(crossings, "MIN_TRIANGLES", 100)
    built = []
    original = exact_module._libigl_winding
    monkeypatch.setattr(exact_module, "_libigl_winding", lambda v, f: built.append(len(f)) or original(v, f))
    v, f = np.asarray(torus.vertices), np.asarray(torus.faces, np.int64)
    ours = ExactSdf(v, f)
    assert isinstance(ours.winding, CrossingWinding) and not built
    assert ours.winding.scene is embree_scene(v, f)[0]
    rng = np.random.default_rng(8)
    points = rng.uniform(-1.5, 1.5, (5000, 3)) * [1, 1, 0.4]
    monkeypatch.setattr(crossings, "MIN_TRIANGLES", 1 << 40)
    reference = ExactSdf(v, f)
    assert built and not isinstance(reference.winding, CrossingWinding)
    assert np.array_equal(ours(points), reference(points))
    monkeypatch.setattr(crossings, "MIN_TRIANGLES", 100)
    assert not isinstance(ExactSdf(v, f[:-3]).winding, CrossingWinding)
    assert not isinstance(ExactSdf(np.concatenate([v, v + 5]), np.concatenate([f, f + len(v)])).winding,
                          CrossingWinding)
    assert not isinstance(ExactSdf(v, f, solid_faces=f[: len(f) // 2]).winding, CrossingWinding)


@pytest.mark.parametrize("name, settings", [("igea.ply", {}), ("fandisk.obj", {"texture": 128})])
def test_a_bake_through_crossings_is_the_bake_through_libigls_tree(monkeypatch, name, settings):
    """A closed scan's vertex bake and a CAD part's texture bake with the crossings' signs: the same AO,
    bit for bit, as with libigl's winding numbers (igea: 269k triangles, one closed shell)."""
    from aobake.pipeline import compute_ao

    path = ASSETS / name
    settings = dict(settings, hidden_rays=0)
    monkeypatch.setattr(crossings, "MIN_TRIANGLES", 1 << 40)
    reference = compute_ao(path, **settings)
    monkeypatch.setattr(crossings, "MIN_TRIANGLES", 1000)
    spy = []
    monkeypatch.setattr(crossings.CrossingWinding, "winding_number",
                        lambda self, p, a=2.0, _f=crossings.CrossingWinding.winding_number: spy.append(len(p)) or _f(self, p, a))
    ours = compute_ao(path, **settings)
    assert spy
    if settings.get("texture"):
        assert all(np.array_equal(a.values, b.values) for a, b in zip(ours.images, reference.images))
    else:
        assert np.array_equal(ours.vertex_ao, reference.vertex_ao)
