"""Least-squares vertex baking (``--vertex-fit``): the fit's closed forms, its regulariser, split vertices,
the encodings it writes, ``auto``'s choice, and high-to-low bakes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import aobake
from aobake.core.errors import SettingsError
from aobake.core.settings import DEFAULTS, BakeSettings
from aobake.io.load import load_scene
from aobake.io.scene import Part, Scene
from aobake.sampling.surface import chosen_parts, subdivision_centroids, surface_samples, with_surface
from aobake.sampling.vertexfit import fit_vertices, welded
from aobake.sampling.vertices import vertex_samples


def _grid(n: int, size: float = 1.0) -> Scene:
    """A flat n x n grid of quads (2 triangles each) in z = 0, normals +z, over [0, size]^2."""
    xs = np.linspace(0, size, n + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    v = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    idx = np.arange(len(v)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return _scene(v, f)


def _scene(v: np.ndarray, f: np.ndarray, normals: np.ndarray | None = None) -> Scene:
    normals = np.tile([0.0, 0.0, 1.0], (len(v), 1)) if normals is None else normals
    return Scene(vertices=v, normals=normals, faces=f.astype(np.int64),
                 parts=(Part(None, None, None, "grid", 0, len(v), 0, len(f)),), source=Path("grid.ply"), format="ply")


def _fit(scene: Scene, signal, radius: float = 0.01, **kw) -> np.ndarray:
    """The least-squares fit of ``signal`` (a function of (N, 3) points) on ``scene``, sampled as a bake
    does (a small ``radius``: the most surface samples a triangle gets)."""
    vertices = vertex_samples(scene)
    surface = surface_samples(scene, vertices, radius, "least-squares", "calcao")
    probes = with_surface(vertices, surface)
    return fit_vertices(scene, surface, vertices.normals, signal(probes.points), probes.active, **kw)


def test_subdivision_centroids_cover_the_triangle_evenly():
    for n in (1, 2, 5):
        table = subdivision_centroids(n)
        assert table.shape == (n * n, 3) and np.allclose(table.sum(axis=1), 1) and (table > 0).all()
        assert np.allclose(table.mean(axis=0), 1 / 3)  # the rule integrates linear functions exactly


def test_an_affine_signal_is_fitted_exactly():
    """Every term of the fit vanishes for an affine signal on a flat mesh: the fit is the signal itself
    (to rounding), whatever the regulariser's weight."""
    scene = _grid(4)

    def affine(p):
        return 0.3 + 0.2 * p[:, 0] + 0.1 * p[:, 1]

    for weight in (0.0, 0.1, 10.0):
        assert np.allclose(_fit(scene, affine, regulariser=weight), affine(scene.vertices), atol=1e-9)


def test_a_nonlinear_signal_on_a_triangle_pair_is_its_l2_projection():
    """On one large triangle pair (a square), the fit of a quadratic without the regulariser and limiter is the
    L2 projection of f onto the linear interpolants (f = 0.3 + x^2 / 2: its projection stays in [0, 1]): M x = b with the exact P1 mass matrix and the exact
    load vector (a degree-5 rule integrates phi_i f, a cubic, exactly)."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    scene = _scene(v, f)

    def signal(p):
        return 0.3 + 0.5 * p[:, 0] ** 2

    got = _fit(scene, signal, regulariser=0.0, limit=False)
    mass, load = np.zeros((4, 4)), np.zeros(4)
    a, b = (0.0597158717, 0.4701420641), (0.7974269853, 0.1012865073)
    rule = [((1 / 3, 1 / 3, 1 / 3), 0.225)] + [(p, 0.1323941527) for p in _perms(*a)] + \
        [(p, 0.1259391805) for p in _perms(*b)]
    for tri in f:
        area = 0.5
        mass[np.ix_(tri, tri)] += area / 12 * (np.ones((3, 3)) + np.eye(3))
        for bary, w in rule:
            x = np.asarray(bary) @ v[tri]
            load[tri] += area * w * np.asarray(bary) * (0.3 + 0.5 * x[0] ** 2)
    projection = np.linalg.solve(mass, load)
    # The fit integrates with 144 centroids a triangle (the midpoint rule on sub-triangles of side 1/12:
    # error ~ h^2 |f''| / 24 ~ 6e-4 of the values) and anchors to the point samples at 1e-3 of the data's
    # weight: within 5e-3.  The point samples are 0.1 from it.
    assert np.abs(got - projection).max() < 5e-3
    assert np.abs(signal(v) - projection).max() > 0.05


def _perms(a, b):
    return [(a, b, b), (b, a, b), (b, b, a)]


def _step(p):
    return np.where(p[:, 0] < 0.37, 0.2, 0.8)


def test_the_regulariser_and_limiter_keep_a_step_free_of_over_and_undershoot():
    """A step from 0.2 to 0.8 across a strip of triangles: the plain least-squares fit rings (values past
    the step's two levels beside it, the Mach bands a viewer sees); the gradient regulariser damps the
    ringing and the limiter keeps every value within the AO read around it, so inside [0.2, 0.8]."""
    scene = _grid(12)
    plain = _fit(scene, _step, regulariser=0.0, limit=False)
    damped = _fit(scene, _step, limit=False)
    kept = _fit(scene, _step)
    overshoot = lambda x: max(0.2 - x.min(), x.max() - 0.8, 0.0)  # noqa: E731
    assert overshoot(plain) > 0.02
    assert overshoot(damped) < overshoot(plain)
    assert overshoot(kept) == 0.0
    # A Mach-band measure: the variation of the values along x beyond the step's own 0.6, each row.
    rows = kept.reshape(13, 13)
    assert np.abs(np.diff(rows, axis=0)).sum(axis=0).max() <= 0.6 + 1e-9


def _seam_and_hard_edge_scene():
    """A flat grid whose middle column of vertices is split (a UV seam: copies at the same position with the
    same normal, the right half's triangles using the copies), and a wall standing on its edge x = 1 with
    its own copies of the edge's vertices, facing the grid (a hard edge: another normal).  Returns the
    scene, the seam's vertices and their copies, the edge's grid vertices and the wall's copies of them."""
    grid = _grid(4)
    v, f = grid.vertices.copy(), grid.faces.copy()
    column = np.flatnonzero(np.isclose(v[:, 0], 0.5))
    copies = len(v) + np.arange(len(column))
    remap = np.arange(len(v))
    remap[column] = copies
    right = v[f].mean(axis=1)[:, 0] > 0.5
    f[right] = remap[f[right]]
    v = np.concatenate([v, v[column]])
    edge = np.flatnonzero(np.isclose(v[:, 0], 1.0))
    edge = edge[np.argsort(v[edge, 1])]
    k = len(edge)
    wall_v = np.concatenate([v[edge], v[edge] + [0, 0, 1.0]])
    wall_f = np.array([[i, i + 1, k + i + 1] for i in range(k - 1)] + [[i, k + i + 1, k + i] for i in range(k - 1)])
    normals = np.concatenate([np.tile([0.0, 0.0, 1.0], (len(v), 1)), np.tile([-1.0, 0, 0], (2 * k, 1))])
    scene = _scene(np.concatenate([v, wall_v]), np.concatenate([f, wall_f + len(v)]), normals)
    return scene, column, copies, edge, len(v) + np.arange(k)


def test_seams_are_tied_and_hard_edges_kept_as_the_file_keeps_them():
    """Copies of a vertex at a UV seam (same position and normal) are one unknown, so one value; the copies
    at a hard edge (another normal) are unknowns of their own, each fitted to its own faces.  Every vertex
    of the file keeps its slot."""
    scene, column, copies, edge, wall_edge = _seam_and_hard_edge_scene()
    unknown, count = welded(scene, vertex_samples(scene).normals, np.arange(len(scene.faces)))
    assert np.array_equal(unknown[column], unknown[copies])
    assert not np.isin(unknown[edge], unknown[wall_edge]).any()
    assert count == len(scene.vertices) - len(column)
    baked = aobake.compute_ao(scene, vertex_fit="least-squares", method="raytrace", rays=64, radius=0.5)
    ao = baked.vertex_ao
    assert ao.shape == (len(scene.vertices),) and baked.report.counts["vertex_fit"] == "least-squares"
    assert np.array_equal(ao[column], ao[copies])
    assert not np.allclose(ao[edge], ao[wall_edge], atol=1e-3)


def test_auto_keeps_points_on_a_dense_scan_and_fits_a_coarse_kit_model():
    scan = load_scene(_asset("stanford-bunny.obj"))
    kit = load_scene(_asset("kenney-city/building-small-c.glb"))
    for scene, expected in ((scan, False), (kit, True)):
        radius = aobake.pipeline.resolve_radius(DEFAULTS, scene)
        fitted, _ = chosen_parts(scene, radius, "auto", "cones")
        assert fitted.all() == expected and fitted.any() == expected
    radius = aobake.pipeline.resolve_radius(DEFAULTS, kit)
    assert not chosen_parts(kit, radius, "auto", "calcao")[0].any()  # calcAO: points (measured; docs/cli.md)
    report = aobake.compute_ao(kit, method="cones").report
    assert report.counts["vertex_fit"] == "least-squares" and report.counts["surface_samples"] > len(kit.faces)
    assert aobake.compute_ao(kit).report.counts["vertex_fit"] == "point"


def _asset(name: str) -> Path:
    from conftest import asset

    return asset(name)


def _formats(path: Path) -> list:
    """Each primitive's attributes as (name, accessor type, component type, count)."""
    import pygltflib

    doc = pygltflib.GLTF2().load(str(path))
    out = []
    for mesh in doc.meshes:
        for prim in mesh.primitives:
            for name, index in sorted(vars(prim.attributes).items()):
                if index is not None:
                    acc = doc.accessors[index]
                    out.append((name, acc.type, acc.componentType, acc.count))
    return out


@pytest.mark.parametrize("encoding", ["color", "uv", "attribute"])
def test_each_encoding_is_written_as_before_and_valid(tmp_path, encoding):
    """The fit changes the values only: the same attributes, accessor types and counts as a point bake's,
    and the output passes the Khronos validator."""
    from conftest import errors_of, validate

    source = _asset("kenney-city/building-small-c.glb")
    outs = {}
    for fit in ("point", "least-squares"):
        outs[fit] = tmp_path / f"{fit}.glb"
        report = aobake.bake(source, outs[fit], encoding=encoding, vertex_fit=fit)
        assert report.counts["vertex_fit"] == fit
    assert _formats(outs["point"]) == _formats(outs["least-squares"])
    assert outs["point"].read_bytes() != outs["least-squares"].read_bytes()
    assert errors_of(validate(outs["least-squares"])[0]) == set()


def test_ply_output_keeps_its_properties(tmp_path):
    source = _asset("deccer-cubes/SM_Deccer_Cubes_Textured_Complex.gltf")
    headers = {}
    for fit in ("point", "least-squares"):
        out = tmp_path / f"{fit}.ply"
        aobake.bake(source, out, vertex_fit=fit)
        data = out.read_bytes()
        headers[fit] = data[: data.index(b"end_header")]
        assert len(data) > len(headers[fit])
    assert headers["point"] == headers["least-squares"]


def test_a_high_to_low_vertex_bake_fits_by_least_squares(tmp_path):
    """A two-triangle floor (the low) over a finer floor with a box on it (the high): least squares reads
    the high surface's AO at the surface samples' projections, from a cage too."""
    import trimesh

    from conftest import box_mesh

    floor = trimesh.creation.box(extents=(2, 2, 0.02))
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(floor.vertices, floor.faces, 0.1))
    high = tmp_path / "high.ply"
    trimesh.util.concatenate([fine, box_mesh((-0.2, -0.2, 0.01), (0.2, 0.2, 0.4))]).export(high)
    v = np.array([[-1.0, -1, 0.01], [1, -1, 0.01], [1, 1, 0.01], [-1, 1, 0.01]])
    low = tmp_path / "low.ply"
    trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False).export(low)
    cage = tmp_path / "cage.ply"
    trimesh.Trimesh(v + [0, 0, 0.05], [[0, 1, 2], [0, 2, 3]], process=False).export(cage)
    for extra in ({}, {"cage": cage}):
        point = aobake.compute_ao(low, high=high, vertex_fit="point", radius=0.5, **extra)
        fitted = aobake.compute_ao(low, high=high, vertex_fit="least-squares", radius=0.5, **extra)
        counts = fitted.report.counts
        assert counts["vertex_fit"] == "least-squares" and counts["surface_samples"] > 0
        assert counts["projected_hits"] > 4  # the surface samples were projected too
        ao = fitted.vertex_ao
        assert ((ao >= 0) & (ao <= 1)).all()
        # The corners are 1.1 m from the box, outside the radius: unoccluded as points; the fit darkens
        # them by the occlusion the box casts over the triangles' middle.
        assert (point.vertex_ao > 0.99).all() and ao.mean() < point.vertex_ao.mean() - 0.01


def test_vertex_fit_is_validated_and_for_vertex_bakes_only():
    with pytest.raises(SettingsError, match="vertex_fit"):
        BakeSettings(vertex_fit="linear")
    from click.testing import CliRunner

    from aobake.tools.cli import main

    result = CliRunner().invoke(main, ["bake", "in.glb", "out.glb", "--texture", "64", "--vertex-fit", "point"])
    assert result.exit_code == 2 and "--vertex-fit applies to vertex bakes" in result.output
