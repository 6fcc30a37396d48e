"""High-to-low bakes (``--high``): closed forms, the projection, cages, bake groups, the floor, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import aobake
from aobake.core.settings import DEFAULTS
from aobake.estimators.calcao import calc_ao
from aobake.fields.exact import ExactSdf
from aobake.geometry.taps import tap_heights
from aobake.io.load import load_scene
from aobake.projection.groups import Groups
from aobake.projection.stage import groups_of, load_high, project_samples, vertex_directions
from aobake.sampling.vertices import vertex_samples
from aobake.tools.cli import main

from conftest import ROOT, errors_of, validate, write_gltf

GROOVE = (-0.13, 0.21)  # the groove's x range (its edges on no texel centre)
DEPTH = 0.2


def boxes_mesh(boxes) -> trimesh.Trimesh:
    """One mesh of axis-aligned boxes ((lo, hi) corners), merged."""
    parts = []
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        b = trimesh.creation.box(extents=hi - lo)
        b.apply_translation((lo + hi) / 2)
        parts.append(b)
    return trimesh.util.concatenate(parts)


def grooved_slab(path):
    """A slab under z = 0 (x, y in [-1, 1]) with a groove along y, DEPTH deep, x in GROOVE."""
    g0, g1 = GROOVE
    mesh = boxes_mesh([((-1, -1, -0.5), (g0, 1, 0)), ((g1, -1, -0.5), (1, 1, 0)), ((g0, -1, -0.5), (g1, 1, -DEPTH))])
    mesh.unmerge_vertices()  # flat normals in the file: the projected points' normals are the faces' (+z there)
    mesh.export(path, include_normals=True)
    return path


def low_plane(path, z=0.05, extent=0.6, name="plane"):
    """A quad at height z over [-extent, extent]^2, UVs over the unit square (u = x, v = -y)."""
    e = extent
    v = np.array([[-e, -e, z], [e, -e, z], [e, e, z], [-e, e, z]])
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)
    return write_gltf(path, [dict(vertices=v, faces=np.array([[0, 1, 2], [0, 2, 3]]), uv=uv,
                                  normals=np.tile([0, 0, 1.0], (4, 1)))])


def groove_oracle(high_path, size, extent, radius):
    """calcAO through the exact field at the point straight below each texel centre, with normal +z."""
    j, i = np.meshgrid(np.arange(size), np.arange(size))
    x = ((j + 0.5) / size * 2 - 1) * extent
    y = -((i + 0.5) / size * 2 - 1) * extent
    inside = (x > GROOVE[0]) & (x < GROOVE[1])
    points = np.column_stack([x.ravel(), y.ravel(), np.where(inside, -DEPTH, 0.0).ravel()])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    scene = load_scene(high_path)
    return calc_ao(ExactSdf(scene.vertices, scene.faces), points, normals, radius).ao.reshape(size, size)


@pytest.mark.parametrize("method", ["exact", "grid"])
def test_groove_texels_are_calcao_at_the_projected_high_point(tmp_path, method):
    high, low = grooved_slab(tmp_path / "high.obj"), low_plane(tmp_path / "low.glb")
    size, radius = 32, 0.3
    baked = aobake.compute_ao(low, high=high, texture=size, uv="existing", radius=radius, method=method,
                              ray_back=0.5, ray_front=0.1, padding=0)
    got = baked.images[0].values
    want = groove_oracle(high, size, 0.6, radius)
    assert want.min() < 0.5  # the groove does darken (so the comparison can fail)
    if method == "exact":
        assert np.abs(got - want).max() < 1e-6  # float32 image values of the same arithmetic
    else:
        cell = DEFAULTS.cell_ratio * radius
        s = radius / 0.13
        bound = 3 * sum(0.95 ** k for k in range(5)) * (cell / 2) / s  # the grid's bound (test_ao_oracles)
        assert np.abs(got - want).max() <= bound
    counts = baked.report.counts  # (texels on the quad's diagonal hold a sample of each triangle)
    assert counts["projected_misses"] == 0 and counts["projected_hits"] == counts["samples"] >= size * size


def test_rays_that_miss_fall_back_or_stay_white(tmp_path):
    """A low plane wider than the high one: beyond the high's edge rays miss; within the ray distance of
    its edge they fall back to the nearest point (the edge), farther out they keep AO 1."""
    high = write_gltf(tmp_path / "high.glb", [dict(vertices=np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0],
                                                                     [-0.5, 0.5, 0]], float),
                                                   faces=np.array([[0, 1, 2], [0, 2, 3]]))])
    xs = np.linspace(-0.95, 0.95, 39)
    gx, gy = np.meshgrid(xs, xs)
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.02)])
    low = tmp_path / "low.ply"
    trimesh.Trimesh(pts, _grid_faces(len(xs)), process=False).export(low)
    reach = 0.1
    low_scene = load_scene(low)
    source = load_high(high)
    settings = DEFAULTS.replace(ray_front=reach, ray_back=reach)
    samples = vertex_directions(low_scene, vertex_samples(low_scene))
    projection = project_samples(low_scene, samples, source, groups_of(low_scene, source, settings), settings)
    p = low_scene.vertices
    outside = np.maximum(np.abs(p[:, 0]), np.abs(p[:, 1])) > 0.5
    gap = np.hypot(np.maximum(np.abs(p[:, 0]) - 0.5, 0), np.maximum(np.abs(p[:, 1]) - 0.5, 0))
    edge = np.hypot(gap, 0.02)
    assert np.array_equal(projection.hit, ~outside)
    assert np.array_equal(projection.fallback, outside & (edge <= reach))
    assert np.array_equal(projection.missed, outside & (edge > reach))
    assert projection.missed.any() and projection.fallback.any()
    baked = aobake.compute_ao(low, high=high, ray_front=reach, ray_back=reach)
    assert (baked.vertex_ao[projection.missed] == 1.0).all()
    assert baked.report.counts["projected_misses"] == int(projection.missed.sum())
    assert any("--miss-map" in w for w in baked.report.warnings)


def _grid_faces(n):
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def test_a_cage_finds_what_the_matching_ray_distance_finds_on_a_convex_case(tmp_path):
    """Low: an icosphere of radius 1.05 around a finer sphere of radius 1; cage: the low pushed out to
    1.1. The cage's rays run radially inward; the normal rays of the smooth low run (nearly) radially too."""
    low_mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.05)
    low_path, cage_path, high_path = tmp_path / "low.ply", tmp_path / "cage.ply", tmp_path / "high.ply"
    low_mesh.export(low_path)
    trimesh.Trimesh(low_mesh.vertices * (1.1 / 1.05), low_mesh.faces, process=False).export(cage_path)
    trimesh.creation.icosphere(subdivisions=5, radius=1.0).export(high_path)
    from aobake.projection.stage import load_cage

    low = load_scene(low_path)
    source = load_high(high_path)
    settings = DEFAULTS.replace(ray_front=0.1, ray_back=0.1)
    samples = vertex_directions(low, vertex_samples(low))
    groups = groups_of(low, source, settings)
    by_rays = project_samples(low, samples, source, groups, settings)
    by_cage = project_samples(low, samples, source, groups, settings, load_cage(cage_path, low).vertices)
    assert by_rays.hit.all() and by_cage.hit.all()
    gap = np.linalg.norm(by_rays.samples.points - by_cage.samples.points, axis=1)
    assert gap.max() < 2e-3  # both land on the unit sphere below the vertex (its facets are ~0.04 wide)
    assert np.abs(np.linalg.norm(by_cage.samples.points, axis=1) - 1).max() < 2e-3


def flat_box(lo, hi, edge=None) -> dict:
    """A box primitive with flat normals (every face its own vertices), tessellated to ``edge``."""
    m = boxes_mesh([(lo, hi)])
    if edge:
        m = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=edge))
    m.unmerge_vertices()
    return dict(vertices=m.vertices, faces=m.faces, normals=m.face_normals[np.arange(len(m.faces)).repeat(3)])


def exploded(tmp_path, gap):
    """Two bake groups, a (a unit box) and b (one ``gap`` to its +x): the low boxes 0.02 larger, tessellated."""
    import pygltflib

    def write(path, suffix, grow, edge):
        a = flat_box(np.full(3, -0.5 - grow), np.full(3, 0.5 + grow), edge)
        b = flat_box(np.array([0.5 + gap - grow, -0.5 - grow, -0.5 - grow]),
                     np.array([1.5 + gap + grow, 0.5 + grow, 0.5 + grow]), edge)
        write_gltf(path, [a, b])
        gltf = pygltflib.GLTF2().load(str(path))
        gltf.nodes[0].name, gltf.nodes[1].name = f"a{suffix}", f"b{suffix}"
        gltf.save(str(path))
        return path
    return write(tmp_path / "low.glb", "_low", 0.02, 0.1), write(tmp_path / "high.glb", "_high", 0.0, None)


def test_projection_stays_in_its_group_and_occlusion_can_be_per_group(tmp_path):
    low, high = exploded(tmp_path, gap=0.03)  # assembled: b 0.03 from a's +x face, nearer than a to a's low face
    low_scene = load_scene(low)
    source = load_high(high)
    settings = DEFAULTS.replace(ray_front=0.1, ray_back=0.1)
    groups = groups_of(low_scene, source, settings)
    assert groups.names == ("a", "b") and list(groups.low) == [0, 1] and list(groups.high) == [0, 1]
    samples = vertex_directions(low_scene, vertex_samples(low_scene))
    projection = project_samples(low_scene, samples, source, groups, settings)
    # every sample lands on its own group's high part ...
    assert np.array_equal(projection.samples.part, samples.part)
    one = Groups(("scene",), np.zeros(2, np.int64), np.zeros(2, np.int64))
    crossing = project_samples(low_scene, samples, source, one, settings)
    assert (crossing.samples.part != samples.part).any()  # ... where one group would let a's +x face reach b
    p = low_scene.vertices
    a_face = (samples.part == 0) & (p[:, 0] > 0.51) & (np.abs(p[:, 1]) < 0.4) & (np.abs(p[:, 2]) < 0.4)
    assert a_face.sum() > 10
    scene = aobake.compute_ao(low, high=high, ray_front=0.1, ray_back=0.1, occlusion="scene")
    group = aobake.compute_ao(low, high=high, ray_front=0.1, ray_back=0.1, occlusion="group")
    assert group.vertex_ao[a_face].min() > 0.99  # a box alone: its faces are unoccluded
    assert scene.vertex_ao[a_face].max() < 0.5  # b's box, touching, occludes them


def test_exploded_parts_do_not_darken_each_other_by_group(tmp_path):
    low, high = exploded(tmp_path, gap=0.05)
    group = aobake.compute_ao(low, high=high, ray_front=0.1, ray_back=0.1, occlusion="group")
    assert group.vertex_ao.min() > 0.99


def test_floor_beside_a_box_is_calcao_beside_a_plane(tmp_path):
    """A tall box standing on the floor (+y up): a vertex on a side face at height z probes horizontally, and
    its taps read min(h, z) (the face behind, the floor below): calcAO beside a plane, in closed form."""
    box = trimesh.creation.box(extents=(1.0, 4.0, 1.0))
    box.apply_translation((0, 2.0, 0))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, max_edge=0.1)
    path = tmp_path / "tower.ply"
    trimesh.Trimesh(v, f).export(path)
    radius = 0.4
    baked = aobake.compute_ao(path, floor="auto", radius=radius, method="exact")
    plain = aobake.compute_ao(path, radius=radius, method="exact")
    p = baked.scene.vertices
    side = (np.abs(p[:, 0] - 0.5) < 1e-9) & (np.abs(p[:, 2]) < 0.2) & (p[:, 1] > 1e-9) & (p[:, 1] < 1.0)
    h = tap_heights(radius)
    s = radius / 0.13
    z = p[side, 1]
    occ = (np.maximum(h[None] - z[:, None], 0) / s * 0.95 ** np.arange(5)).sum(axis=1)
    want = np.clip(1 - 3 * occ, 0, 1)
    assert np.abs(baked.vertex_ao[side] - want).max() < 1e-9
    assert want.min() < 0.5 and (plain.vertex_ao[side] > 0.999).all()  # without --floor: unoccluded


def test_bad_high_to_low_input(tmp_path):
    low = low_plane(tmp_path / "low.glb")
    out = tmp_path / "out.glb"
    runner = CliRunner()
    missing = runner.invoke(main, ["bake", str(low), str(out), "--high", str(tmp_path / "nope.obj")])
    assert missing.exit_code == 3 and "nope.obj" in missing.output
    far = grooved_slab(tmp_path / "far.obj")
    moved = trimesh.load(far)
    moved.apply_translation((100, 0, 0))
    moved.export(tmp_path / "far.obj")
    apart = runner.invoke(main, ["bake", str(low), str(out), "--high", str(tmp_path / "far.obj")])
    assert apart.exit_code == 3 and "ray distance" in apart.output and "box" in apart.output
    cage = tmp_path / "cage.ply"
    trimesh.creation.icosphere(subdivisions=1).export(cage)
    bad_cage = runner.invoke(main, ["bake", str(low), str(out), "--high", str(grooved_slab(tmp_path / "h.obj")),
                                    "--cage", str(cage)])
    assert bad_cage.exit_code == 3 and "topology" in bad_cage.output
    folder = tmp_path / "parts"
    folder.mkdir()
    for name in ("wheel_high.obj", "door_high.obj"):
        trimesh.creation.box().export(folder / name)
    unpaired = runner.invoke(main, ["bake", str(low), str(out), "--high", str(folder)])
    assert unpaired.exit_code == 3 and "pairs" in unpaired.output
    lonely = runner.invoke(main, ["bake", str(low), str(out), "--ray-front", "0.1"])
    assert lonely.exit_code == 2 and "--high" in lonely.output
    assert not out.exists()


def test_command_line_texture_bake_with_miss_map_is_valid_gltf(tmp_path):
    high, low = grooved_slab(tmp_path / "high.obj"), low_plane(tmp_path / "low.glb", extent=1.3)
    out, misses = tmp_path / "out.glb", tmp_path / "misses.png"
    result = CliRunner().invoke(main, ["bake", str(low), str(out), "--high", str(high), "--texture", "64", "--uv",
                                       "existing", "--ray-back", "0.3", "--miss-map", str(misses), "--report",
                                       str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    assert "missed" in result.stderr or "nearest point" in result.stderr  # the low reaches past the high
    from conftest import read_image

    colours = read_image(misses)
    assert colours.shape == (64, 64, 3)
    red = (colours[:, :, 0] > 0.9) & (colours[:, :, 1] < 0.1)
    yellow = (colours[:, :, 0] > 0.9) & (colours[:, :, 1] > 0.8) & (colours[:, :, 2] < 0.1)
    grey = np.abs(colours - 0.35).max(axis=2) < 0.01
    # the corners lie 0.43 from the slab, past the 0.3 reach: missed; the edge's fringe fell back; the middle hit
    assert red[0, 0] and red[-1, -1] and yellow.any() and grey[32, 32] and grey.mean() > 0.4
    assert errors_of(validate(out)[0]) == set()


def test_blender_selected_to_active_agrees_with_the_ray_traced_bake(tmp_path):
    """The peer: Blender's selected-to-active Cycles AO bake of the grooved slab onto the plane above it,
    and aobake's --method raytrace high-to-low bake of the same pair, agree within Monte Carlo noise on the
    texels both bake (an independent check of the projection: both land straight below each texel)."""
    import shutil
    import subprocess

    from conftest import IN_CI

    blender = shutil.which("blender")
    if blender is None:
        if IN_CI:
            pytest.fail("blender is not installed in CI (.ci/run installs Debian's package)")
        pytest.skip("blender not installed (apt-get install blender python3-numpy)")
    slab = boxes_mesh([((-1, -1, -0.5), (GROOVE[0], 1, 0)), ((GROOVE[1], -1, -0.5), (1, 1, 0)),
                       ((GROOVE[0], -1, -0.5), (GROOVE[1], 1, -DEPTH))])
    slab.unmerge_vertices()
    high = write_gltf(tmp_path / "high.glb", [dict(vertices=slab.vertices, faces=slab.faces,
                                                   normals=slab.face_normals.repeat(3, axis=0))])
    low = low_plane(tmp_path / "low.glb")
    size, radius, samples = 32, 0.3, 256
    out = tmp_path / "blender.npy"
    script = ROOT / "tests" / "blender" / "bake_selected_to_active.py"
    run = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "9", "--python", str(script), "--",
                          str(low), str(high), "UVMap", str(size), str(samples), str(radius), "0.1", "0.5", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and out.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    theirs = np.load(out)
    ours = aobake.compute_ao(low, high=high, texture=size, uv="existing", radius=radius, method="raytrace",
                             rays=samples, ray_front=0.1, ray_back=0.5, padding=0).images[0].values
    both = np.zeros((size, size), bool)
    both[1:-1, 1:-1] = True  # (the image's border texels: each rasteriser's own edge rule)
    assert np.abs(ours - theirs)[both & (ours > 0.999)].max() < 0.02  # the open top: white in both
    both &= (ours < 0.999) | (theirs < 0.999)  # the groove, where the noise and the projection matter
    assert both.sum() > 150
    diff = (ours - theirs)[both]
    noise = np.sqrt(np.clip(ours * (1 - ours), 0, None) / samples)[both]  # each bake's standard error
    assert theirs[both].min() < 0.6  # the groove shows in Blender's bake too (so the comparison can fail)
    assert abs(diff.mean()) < 3 * np.sqrt(2) * noise.mean() / np.sqrt(both.sum()) + 0.01
    assert np.abs(diff).mean() < 2 * np.sqrt(2) * noise.mean() + 0.01


def test_a_cage_over_a_flat_low_bakes_the_texels_its_normal_rays_bake(tmp_path):
    """The plane's cage is the plane lifted (same topology and UVs): from each texel's cage point the ray
    runs straight down, as the normal rays do, so the two texture bakes are the same."""
    high, low = grooved_slab(tmp_path / "high.obj"), low_plane(tmp_path / "low.glb")
    cage = low_plane(tmp_path / "cage.glb", z=0.12)
    common = dict(high=high, texture=32, uv="existing", radius=0.3, method="exact", ray_back=0.5, ray_front=0.1)
    by_rays = aobake.compute_ao(low, **common).images[0].values
    by_cage = aobake.compute_ao(low, cage=cage, **common)
    assert by_cage.report.counts["projected_hits"] == by_cage.report.counts["samples"]
    assert np.abs(by_cage.images[0].values - by_rays).max() < 1e-6 and by_rays.min() < 0.5


def test_a_low_box_around_a_bevelled_box_bakes_calcao_at_an_independent_projection(tmp_path):
    """A chamfered high box inside a tessellated low box: each low vertex's AO is calcAO (exact field) at the
    point a second implementation projects it to: a brute-force Moller-Trumbore test of every ray against
    every high triangle, along the area-weighted normal summed over the vertex's faces, both ways within
    the ray distances, nearer hit."""
    from itertools import permutations, product

    a, b = 0.5, 0.42  # the chamfer: every edge of the unit cube cut back to 0.42
    corners = {tuple(s * np.array(p)) for p in permutations((a, b, b)) for s in product((-1, 1), repeat=3)}
    hull = trimesh.convex.convex_hull(np.array(sorted(corners)))
    high = write_gltf(tmp_path / "high.glb", [dict(vertices=hull.vertices, faces=hull.faces,
                                                   normals=hull.vertex_normals)])  # smooth: AO varies on it
    high_mesh = load_scene(high)  # (float32 in the file: the oracle reads what aobake reads)
    low_mesh = trimesh.creation.box(extents=(1.1, 1.1, 1.1))
    low_mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(low_mesh.vertices, low_mesh.faces, max_edge=0.2))
    low = tmp_path / "low.ply"
    low_mesh.export(low)
    front, back, radius = 0.1, 0.3, 0.25
    baked = aobake.compute_ao(low, high=high, method="exact", radius=radius, ray_front=front, ray_back=back)

    v, f = baked.scene.vertices, baked.scene.faces  # (the PLY's vertices, as aobake loaded them)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    normal = np.zeros_like(v)
    for k in range(3):
        np.add.at(normal, f[:, k], cross)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    tri = high_mesh.vertices[high_mesh.faces]  # (T, 3, 3)
    best = np.full(len(v), np.inf)
    hit_face = np.full(len(v), -1)
    hit_point = np.zeros_like(v)
    for sign, limit in ((1.0, front), (-1.0, back)):
        t = moller_trumbore(v, sign * normal, tri)  # (N, T) distances, inf where missed
        t[t > limit] = np.inf
        nearest = t.argmin(axis=1)
        dist = t[np.arange(len(v)), nearest]
        closer = dist < best
        best[closer], hit_face[closer] = dist[closer], nearest[closer]
        hit_point[closer] = v[closer] + sign * dist[closer, None] * normal[closer]
    assert (hit_face >= 0).all()
    corner = tri[hit_face]
    e0, e1, e2 = corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0], hit_point - corner[:, 0]
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = (e2 * e0).sum(1), (e2 * e1).sum(1)
    den = d00 * d11 - d01 * d01
    wu, wv = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    weights = np.column_stack([1 - wu - wv, wu, wv])
    shading = (weights[:, :, None] * high_mesh.normals[high_mesh.faces[hit_face]]).sum(axis=1)
    shading /= np.linalg.norm(shading, axis=1, keepdims=True)
    want = calc_ao(ExactSdf(high_mesh.vertices, high_mesh.faces), hit_point, shading, radius).ao
    assert want.min() < 0.95 and want.std() > 0.01  # the smooth normals tilt: AO varies with the hit point
    assert np.abs(baked.vertex_ao - want).max() < 1e-6
    face_normal = np.cross(e0, e1)
    face_normal /= np.linalg.norm(face_normal, axis=1, keepdims=True)
    assert (np.abs(face_normal).max(axis=1) < 0.99).sum() > 20  # samples near the low box's edges reach bevels


def moller_trumbore(origins, directions, tri):
    """(N, T) distance along each ray to each triangle (inf where it misses or lies behind)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(directions[:, None, :], e2[None])
    det = (e1[None] * p).sum(-1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origins[:, None, :] - tri[None, :, 0]
    u = (s * p).sum(-1) * inv
    q = np.cross(s, e1[None])
    w = (directions[:, None, :] * q).sum(-1) * inv
    t = (e2[None] * q).sum(-1) * inv
    eps = 1e-9  # rays through a shared edge or vertex (this test's symmetric boxes have many) hit both sides
    hit = ok & (u >= -eps) & (w >= -eps) & (u + w <= 1 + eps) & (t >= 0)
    return np.where(hit, t, np.inf)



def test_a_projection_too_big_for_memory_is_refused_first(tmp_path, monkeypatch):
    from aobake.core import budget
    from aobake.core.errors import ResourceError

    high, low = grooved_slab(tmp_path / "high.obj"), low_plane(tmp_path / "low.glb")
    monkeypatch.setattr(budget, "available_bytes", lambda: 4 << 10)  # a 4 KiB machine
    with pytest.raises(ResourceError, match="projecting 4 samples onto 36 high-poly triangles"):
        aobake.compute_ao(low, high=high)


def test_the_output_never_overwrites_the_high_poly_source_or_the_cage(tmp_path):
    high, low = grooved_slab(tmp_path / "high.obj"), low_plane(tmp_path / "low.glb")
    as_glb = low_plane(tmp_path / "high.glb", z=-0.1)  # a high-poly source the output path could name
    before = as_glb.read_bytes()
    runner = CliRunner()
    clash = runner.invoke(main, ["bake", str(low), str(as_glb), "--high", str(as_glb), "--ray-back", "0.5"])
    assert clash.exit_code == 1 and "never overwrites" in clash.output and as_glb.read_bytes() == before
    cage = low_plane(tmp_path / "cage.glb", z=0.1)
    cage_bytes = cage.read_bytes()
    clash = runner.invoke(main, ["bake", str(low), str(cage), "--high", str(high), "--cage", str(cage)])
    assert clash.exit_code == 1 and "never overwrites" in clash.output and cage.read_bytes() == cage_bytes


def test_bounded_closest_points_match_libigl_and_are_built_once():
    """geometry.closest: fcpw's bounded search finds libigl's closest triangle and point (float32 rounding)
    and nothing past its bound; the scene is reused for the same mesh (the projection's fallbacks and the
    field's band read one tree) and rebuilt for another."""
    import igl

    from aobake.geometry import closest

    mesh = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 3))
    points *= (rng.uniform(0.7, 1.3, 500) / np.linalg.norm(points, axis=1))[:, None]
    search = closest.closest_points(v, f)
    d, face, at = search.query(points, 0.2, closest=True)
    tree = igl.AABB()
    tree.init(v, f)
    d2, want_face, want_at = tree.squared_distance(v, f, points)
    want = np.sqrt(d2)
    near = want < 0.2 - 1e-5
    assert near.sum() > 300 and (want >= 0.2 + 1e-5).sum() > 50
    np.testing.assert_allclose(d[near], want[near], atol=1e-5)
    np.testing.assert_allclose(at[near], want_at[near], atol=1e-5)
    tri = v[f[face[near]]]  # the triangle found holds the point found (ties on edges may pick either side)
    on = [igl.point_simplex_squared_distance(at[near][i], tri[i], np.array([[0, 1, 2]]), 0)[0]
          for i in range(len(tri))]
    assert np.sqrt(np.max(on)) < 1e-5
    assert np.all(np.isinf(d[want >= 0.2 + 1e-5])) and np.all(face[want >= 0.2 + 1e-5] == -1)
    assert closest.closest_points(v.copy(), f.copy()) is search
    assert closest.closest_points(v * 2, f) is not search
