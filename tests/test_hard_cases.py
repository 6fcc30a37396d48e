"""Hard cases: two-sided sheets, normals that point into solids, scale and offset, cell boundaries,
conflicting flags and unwritable folders; on constructed meshes (closed forms) and on the real assets."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
from click.testing import CliRunner

from aobake.tools.cli import main
from aobake.core.errors import OutputError
from aobake.io.gltf import open_document
from aobake.io.load import load_scene
from aobake.pipeline import bake
from aobake.core.settings import DEFAULTS
from aobake.io.files import check_folder

from conftest import ROOT, asset, box_mesh, write_gltf

H = np.array([0.01, 0.04, 0.07, 0.10, 0.13])
A = 0.95 ** np.arange(5)
SAMPLE = ROOT / "samples" / "blocks.glb"


def occlusion_values(path, mesh=0):
    doc = open_document(path)
    return doc.accessor(doc.gltf.meshes[mesh].primitives[0].attributes._OCCLUSION).ravel()


def card_over_floor(tmp_path, gap=0.1, double_sided=True):
    """A 0.4-wide horizontal card ``gap`` above a closed floor slab (its top at y = 0)."""
    card_v = np.array([[-0.2, gap, -0.2], [0.2, gap, -0.2], [0.2, gap, 0.2], [-0.2, gap, 0.2]])
    floor = box_mesh((-1, -0.3, -1), (1, 0, 1))
    materials = [pygltflib.Material(name="card", doubleSided=double_sided), pygltflib.Material(name="floor")]
    return write_gltf(tmp_path / f"card{int(double_sided)}.glb", [
        dict(vertices=card_v, faces=np.array([[0, 2, 1], [0, 3, 2]]), normals=np.tile([0, 1, 0], (4, 1)), material=0),
        dict(vertices=floor.vertices, faces=floor.faces, material=1)], materials)


def card_back_ao(gap=0.1):
    """calcAO probing down from the card: the card itself h away, the floor gap - h (inside it: negative)."""
    d = np.where(H < gap, np.minimum(H, gap - H), gap - H)
    return float(np.clip(1 - 3 * ((H - d) * A).sum(), 0, 1))


@pytest.mark.parametrize("double_sided, mode, two_sided", [(True, "auto", True), (False, "auto", False),
                                                           (False, "on", True), (True, "off", False)])
def test_a_card_is_two_sided_where_its_material_says_so(tmp_path, double_sided, mode, two_sided):
    src = card_over_floor(tmp_path, double_sided=double_sided)
    out = tmp_path / "o.glb"
    report = bake(src, out, DEFAULTS.replace(radius=0.13, method="exact", encoding="attribute", two_sided=mode))
    ao = occlusion_values(out)
    expected = 0.5 * (1.0 + card_back_ao()) if two_sided else 1.0  # the top sees nothing within R
    assert np.abs(ao - expected).max() < 1e-9
    assert report.counts["two_sided_samples"] == (4 if two_sided else 0)


def test_two_sided_through_the_grid(tmp_path):
    src = card_over_floor(tmp_path)
    out = tmp_path / "o.glb"
    bake(src, out, DEFAULTS.replace(radius=0.13, encoding="attribute"))
    assert np.abs(occlusion_values(out) - 0.5 * (1.0 + card_back_ao())).max() < 0.02


def test_a_two_sided_card_through_the_cones_is_the_ray_tracers(tmp_path):
    """The cones get the two-sided stage as every estimator does: the card's AO is the mean of its open top
    and its back over the floor, as the ray tracer's (1024 rays) within 0.05."""
    src = card_over_floor(tmp_path)
    got = {}
    for method in ("cones", "raytrace"):
        out = tmp_path / f"{method}.glb"
        bake(src, out, DEFAULTS.replace(radius=0.13, method=method, rays=1024, encoding="attribute"))
        got[method] = occlusion_values(out)[:4]  # the card's four vertices
    assert np.all(got["cones"] < 0.95) and np.all(got["cones"] > 0.5)
    assert np.abs(got["cones"] - got["raytrace"]).max() < 0.05


def test_normals_pointing_into_a_solid_are_turned(tmp_path):
    """A subdivided box whose file normals point into it on the 9 inner vertices of its +x face (a flipped
    normal, the winding intact): probed along them those came out black.  Turned, they see nothing (a
    lone convex box): AO 1.  (A corner's inward tap lies on the next faces, at distance 0: corners and
    edges are left alone.  Where the winding itself is wrong the winding number is, too; bunny.ply below.)"""
    import trimesh

    box = trimesh.creation.box(extents=(1, 1, 1))
    for _ in range(2):
        box = box.subdivide()
    inner = np.flatnonzero((np.abs(box.vertices[:, 0] - 0.5) < 1e-9) & (np.abs(box.vertices[:, 1:]) < 0.5 - 1e-9).all(1))
    assert len(inner) == 9
    normals = np.array(box.vertex_normals)
    normals[inner] *= -1
    src = write_gltf(tmp_path / "box.glb", [dict(vertices=box.vertices, faces=box.faces, normals=normals)])
    for method in ("exact", "grid"):
        out = tmp_path / f"{method}.glb"
        report = bake(src, out, DEFAULTS.replace(method=method, encoding="attribute"))
        ao = occlusion_values(out)
        assert report.counts["normals_turned"] == 9, method
        assert ao[inner].min() > 1 - 1e-6 and ao.min() > 0.5, method  # the grid reads float32 distances
        assert any("pointed into a solid" in w for w in report.warnings)


def test_inconsistent_winding_on_a_real_scan():
    """bunny.ply: 125 non-manifold edges, 87 duplicate faces, inconsistent winding."""
    from aobake.backends import estimator_for
    from aobake.estimators.stage import evaluate
    from aobake.sampling.vertices import vertex_samples
    from aobake.fields.build import build_field

    scene = load_scene(asset("bunny.ply"))
    samples = vertex_samples(scene)
    radius = 0.1 * scene.diagonal
    occlusion = build_field(scene, samples, radius, DEFAULTS)
    # the field's own answer: what its signs give (the default also ray traces the vertices a hair under a
    # fold of the scan's surface, which the rays find truly dark: 0.11% of them under 0.05)
    field_only = DEFAULTS.replace(hidden_rays=0)
    ao = evaluate(estimator_for(field_only), occlusion, samples, radius, field_only).ao
    assert occlusion.flipped > 0
    assert np.isfinite(ao).all() and ao.min() >= 0 and ao.max() <= 1
    assert (ao[samples.active] < 0.05).mean() < 0.001  # black vertices: 9 before, 2 after (of 8,171)


def test_flat_sheet_has_no_black_side():
    """alligator.obj: an exactly flat single-sided sheet, 1000 units wide; nothing occludes it."""
    from aobake.backends import estimator_for
    from aobake.estimators.stage import evaluate
    from aobake.sampling.vertices import vertex_samples
    from aobake.fields.build import build_field

    scene = load_scene(asset("alligator.obj"))
    samples = vertex_samples(scene)
    radius = 0.1 * scene.diagonal
    for mode in ("off", "on"):
        settings = DEFAULTS.replace(two_sided=mode)
        occlusion = build_field(scene, samples, radius, settings)
        assert occlusion.sheets == ((0,) if mode == "on" else ())  # a lone single-sided part is not tested
        ao = evaluate(estimator_for(settings), occlusion, samples, radius, settings).ao
        assert ao[samples.active].min() > 0.99, mode


def test_triangle_soup_bakes_in_range(tmp_path):
    out = tmp_path / "soup.glb"
    bake(asset("soup.stl"), out, DEFAULTS.replace(encoding="attribute", two_sided="on"))
    ao = occlusion_values(out)
    assert np.isfinite(ao).all() and 0 <= ao.min() and ao.max() <= 1 and ao.mean() > 0.3


@pytest.mark.parametrize("scale, offset", [(1e-4, 0.0), (1e5, 0.0), (1.0, 1e6)])
@pytest.mark.parametrize("method", ["auto", "cones"])
def test_scale_and_offset_through_the_whole_bake(tmp_path, scale, offset, method):
    """spot (1.7 units) scaled to 0.17 mm and to 170 km, and moved 1e6 units away: the same AO within
    1e-4 through the default grid (coordinates are centred before float64 arithmetic)."""
    import trimesh

    mesh = trimesh.load(asset("spot/spot_triangulated.obj"), process=False, force="mesh")

    def obj(path, vertices):  # OBJ text keeps float64 (a glTF's float32 can't hold 1e6 + 1e-7)
        lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in vertices] + [f"f {a} {b} {c}" for a, b, c in mesh.faces + 1]
        path.write_text("\n".join(lines) + "\n")
        return path

    base = obj(tmp_path / "base.obj", mesh.vertices)
    moved = obj(tmp_path / "moved.obj", mesh.vertices * scale + offset)
    settings = DEFAULTS.replace(encoding="attribute", method=method)
    bake(base, tmp_path / "a.glb", settings)
    bake(moved, tmp_path / "b.glb", settings)
    a, b = occlusion_values(tmp_path / "a.glb"), occlusion_values(tmp_path / "b.glb")
    assert np.abs(a - b).max() < 1e-4, np.abs(a - b).max()


def test_samples_exactly_on_cell_boundaries(tmp_path):
    """A unit box whose vertices and taps fall on grid planes (R = 1.2, cell R/12 = 0.1): finite, in
    range, and within the grid's error of the exact SDF."""
    box = box_mesh((0, 0, 0), (1, 1, 1))
    floor = box_mesh((-1, -1, -1), (2, 0, 2))
    src = write_gltf(tmp_path / "b.glb", [dict(vertices=box.vertices, faces=box.faces),
                                          dict(vertices=floor.vertices, faces=floor.faces)])
    grid, exact = tmp_path / "g.glb", tmp_path / "e.glb"
    bake(src, grid, DEFAULTS.replace(radius=1.2, encoding="attribute"))
    bake(src, exact, DEFAULTS.replace(radius=1.2, encoding="attribute", method="exact"))
    for k in (0, 1):
        g, e = occlusion_values(grid, k), occlusion_values(exact, k)
        assert np.isfinite(g).all() and g.min() >= 0 and g.max() <= 1
        assert np.abs(g - e).max() < 0.03


@pytest.mark.parametrize("args, both", [
    (["--format", "exr"], ("--format", "--texture")),
    (["--bit-depth", "16"], ("--bit-depth", "--texture")),
    (["--supersample", "2"], ("--supersample", "--texture")),
    (["--pack-orm"], ("--pack-orm", "--texture")),
    (["--texture", "64", "--encoding", "uv"], ("--encoding", "--texture")),
    (["--rays", "16"], ("--rays", "--method raytrace")),
    (["--method", "raytrace", "--probes", "5"], ("--probes", "--method raytrace")),
    (["--radius", "1", "--radius-fraction", "0.1"], ("--radius", "--radius-fraction")),
])
def test_conflicting_flags_name_both(tmp_path, args, both):
    result = CliRunner().invoke(main, ["bake", str(SAMPLE), str(tmp_path / "o.glb"), *args])
    assert result.exit_code == 2
    assert all(flag in result.output for flag in both), result.output
    assert not (tmp_path / "o.glb").exists()


def test_read_only_output_folder_is_refused_first(tmp_path, monkeypatch):
    import os

    real = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if mode == os.W_OK else real(path, mode))
    with pytest.raises(OutputError, match="not writable"):
        check_folder(tmp_path / "o.glb")
    with pytest.raises(OutputError, match="not writable"):
        bake(SAMPLE, tmp_path / "o.glb")
    assert not any(tmp_path.iterdir())


def test_zero_and_non_finite_normals_are_recomputed(tmp_path):
    """File normals of zero length, NaN and Inf are recomputed from the faces: the same AO as a file
    without normals, and the count in the report."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=2)
    floor = box_mesh((-2, -1.5, -2), (2, -1, 2))
    normals = np.array(sphere.vertex_normals)
    normals[0] = 0.0
    normals[1] = np.nan
    normals[2] = [np.inf, 0, 0]
    broken = write_gltf(tmp_path / "broken.glb", [dict(vertices=sphere.vertices, faces=sphere.faces, normals=normals),
                                                  dict(vertices=floor.vertices, faces=floor.faces)])
    plain = write_gltf(tmp_path / "plain.glb", [dict(vertices=sphere.vertices, faces=sphere.faces),
                                                dict(vertices=floor.vertices, faces=floor.faces)])
    settings = DEFAULTS.replace(encoding="attribute", radius=0.8)
    report = bake(broken, tmp_path / "a.glb", settings)
    bake(plain, tmp_path / "b.glb", settings)
    a, b = occlusion_values(tmp_path / "a.glb"), occlusion_values(tmp_path / "b.glb")
    assert np.isfinite(a).all()
    assert np.abs(a[:3] - b[:3]).max() < 1e-6
    assert any("3 normal(s) zero or not finite: recomputed" in w for w in report.warnings)


def _flat_step(tmp_path):
    """A floor (z = 0, x in [0, 10], normal +z) and a wall rising from its edge (x = 0, normal +x), one
    part, flat shaded: the edge's vertices are split, one copy per face with that face's normal."""
    ys = [-10.0, -1.0, 0.0, 1.0, 10.0]
    floor = np.array([(x, y, 0.0) for y in ys for x in (0.0, 10.0)])
    wall = np.array([(0.0, y, z) for y in ys for z in (0.0, 10.0)])
    strips = [(2 * k, 2 * k + 1, 2 * k + 3, 2 * k + 2) for k in range(len(ys) - 1)]
    faces = [(a, b, c) for a, b, c, d in strips] + [(a, c, d) for a, b, c, d in strips]
    faces += [(len(floor) + a, len(floor) + d, len(floor) + c) for a, b, c, d in strips]
    faces += [(len(floor) + a, len(floor) + c, len(floor) + b) for a, b, c, d in strips]
    normals = np.vstack([np.tile([0.0, 0.0, 1.0], (len(floor), 1)), np.tile([1.0, 0.0, 0.0], (len(wall), 1))])
    path = write_gltf(tmp_path / "step.glb", [dict(vertices=np.vstack([floor, wall]), faces=np.array(faces),
                                                   normals=normals)])
    edge = [2, 4, 6] + [len(floor) + i for i in (2, 4, 6)]  # the floor's and the wall's copies at y = -1, 0, 1
    return path, edge


def test_rays_from_a_hard_edge_vertex_see_the_other_face_as_a_ray_tracer_should(tmp_path):
    """A vertex of a concave 90-degree edge sees half its hemisphere (the other face blocks the rest):
    AO 1/2 exactly, by symmetry.  Lifted along its own normal the copy stayed in the other face's plane and
    Embree counted every ray as a hit at t = 0 (AO 0); the rays now start off both faces (the mean normal
    of the position).  kenney-city's building, all hard edges: its vertex AO read 0.396 against 0.550."""
    from aobake import compute_ao

    path, edge = _flat_step(tmp_path)
    ao = compute_ao(path, DEFAULTS.replace(method="raytrace", rays=1024, radius=1.0, vertex_fit="point")).vertex_ao
    assert np.abs(ao[edge] - 0.5).max() < 0.02, ao[edge]
    cones = compute_ao(path, DEFAULTS.replace(method="cones", radius=1.0, vertex_fit="point")).vertex_ao  # (its hidden rays: the same)
    assert np.isfinite(cones).all() and ((0 <= cones) & (cones <= 1)).all()


def test_rays_from_a_convex_hard_edge_vertex_are_free():
    """A flat-shaded cube alone: every vertex's hemisphere (about its face's normal) is free of the cube."""
    import trimesh

    from aobake.estimators.raytrace import lift_directions, raytrace_ao
    from aobake.sampling.vertices import Samples

    cube = trimesh.creation.box()
    cube.unmerge_vertices()
    corners = np.hstack([cube.vertices[cube.faces.ravel()], np.repeat(cube.face_normals, 3, axis=0)])
    corners = np.unique(corners.round(9), axis=0)  # 24 vertices: each corner once per face, as a file has them
    points, normals = corners[:, :3], corners[:, 3:]
    samples = Samples(points, normals, np.ones(len(points), bool), part=np.zeros(len(points), np.int64),
                      at_vertices=True)
    lift = lift_directions(samples)
    assert np.allclose(np.abs(lift), 1 / np.sqrt(3))  # a corner's three faces: the diagonal
    ao = raytrace_ao(np.asarray(cube.vertices), np.asarray(cube.faces), points, normals, 0.5, 256, lift=lift).ao
    assert (ao == 1.0).all()
    top = np.where(normals[:, 2] > 0.5, 1, 0)  # the top face another part (a material of its own): the truck has
    split = Samples(points, normals, np.ones(len(points), bool), part=top, at_vertices=True)  # such seams
    lift = lift_directions(split)  # across parts too: within its part the top's copy had only its own normal,
    assert np.allclose(np.abs(lift), 1 / np.sqrt(3))  # which leaves it in the side faces' planes (AO 0 there)
    ao = raytrace_ao(np.asarray(cube.vertices), np.asarray(cube.faces), points, normals, 0.5, 256, lift=lift).ao
    assert (ao == 1.0).all()
    turned = Samples(points, -normals, np.ones(len(points), bool), part=np.zeros(len(points), np.int64),
                     at_vertices=True)
    lift = lift_directions(turned)  # the mean of turned normals leans with them: still off the surface
    assert ((lift * -normals).sum(axis=1) > 0).all()
    for case in (samples, split, turned):  # a few rows' lifts, from the samples at their positions alone
        rows = np.array([0, 5, 6, 23])
        assert (lift_directions(case, rows) == lift_directions(case)[rows]).all()


@pytest.mark.parametrize("name", ["ADIS16480.STL", "mode5.gltf", "CesiumMilkTruck.glb"])
def test_the_cheap_signs_hold_with_room_to_spare_on_open_shells(name):
    """The winding number's cheap expansion decides a tap's side alone only more than ``SIGN_MARGIN`` from
    1/2; on the taps of open CAD shells it errs by up to 0.46 (ADIS16480.STL), and with a margin of 0.25
    one tap's cheap value lay 0.001 short of the wrong side.  Against libigl at accuracy 4: every point it
    calls clear is at least 0.1 away from flipping, and the settled signs are the accurate ones wherever w
    is not 1/2 itself."""
    from aobake.analysis.shells import classify_parts
    from aobake.fields.build import exact_sdf
    from aobake.geometry.taps import tap_heights
    from aobake.sampling.vertices import vertex_samples

    scene = load_scene(asset(name))
    samples = vertex_samples(scene)
    exact = exact_sdf(scene, DEFAULTS, classify_parts(scene, DEFAULTS))
    heights = tap_heights(0.1 * scene.diagonal, DEFAULTS.taps)
    on = samples.active
    taps = (samples.points[on, None] + samples.normals[on, None] * heights[None, :, None]).reshape(-1, 3)
    taps = np.ascontiguousarray(taps[np.random.default_rng(0).permutation(len(taps))[:30_000]] - exact.center)
    accurate = exact.winding.winding_number(taps, 4.0)
    cheap = exact.winding.winding_number(taps, 1.0)
    sign, clear = exact.clear_sign(taps)
    room = np.abs(np.abs(cheap[clear]) - 0.5) - np.abs(cheap[clear] - accurate[clear])
    assert room.min() > 0.1
    decided = np.abs(np.abs(accurate) - 0.5) > 0.01  # (open rims put taps where w is 1/2 itself: 0.5% of mode5's)
    assert (exact.sign(taps)[decided] == np.where(np.abs(accurate) > 0.5, -1.0, 1.0)[decided]).all()
