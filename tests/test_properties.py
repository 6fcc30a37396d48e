"""Properties of calcAO on random scenes of boxes, with hypothesis.

Values stay in [0, 1] and finite; scaling mesh and radius together and
translating leave AO unchanged; 90-degree rotations give the same AO (exactly
with the exact SDF, up to the grid's error with the grid); adding disjoint
geometry never raises AO (exact SDF); the same bake twice gives the same bytes.

Each states the precision it holds to, derived from the float resolution of the input where it stands
(``rounding_bound``), and draws the same examples on every run (tests/conftest.py's "repro" profile): a
failure is a real one.
"""

from __future__ import annotations

import numpy as np
import trimesh
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from aobake.estimators.calcao import calc_ao
from aobake.io.scene import Scene
from aobake.pipeline import bake
from aobake.sampling.vertices import vertex_samples
from aobake.fields.exact import ExactSdf
from aobake.fields.grid import sample_grid
from aobake.core.settings import DEFAULTS

from conftest import ROOT

SAMPLE = ROOT / "samples" / "blocks.glb"
PROPS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FALLOFF_SUM = (0.95 ** np.arange(5)).sum()  # calcAO's 5 tap weights
SHORTEST = 0.1  # the shortest box edge the strategy draws (before any scale)

box = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2),
                st.floats(0.1, 1.5), st.floats(0.1, 1.5), st.floats(0.1, 1.5))


def scene_of(boxes) -> Scene:
    meshes = []
    for x, y, z, a, b, c in boxes:
        m = trimesh.creation.box(extents=(a, b, c))
        m.apply_translation((x, y, z))
        meshes.append(m)
    mesh = trimesh.util.concatenate(meshes)
    v = np.asarray(mesh.vertices, np.float64)
    return Scene(v, np.full_like(v, np.nan), np.asarray(mesh.faces, np.int64), (), ROOT, "obj")


def rounding_bound(vertices: np.ndarray, radius: float, shortest: float, ulps: float = 1.0) -> float:
    """How far calcAO (5 taps, falloff 0.95, strength 3, exact SDF) may move when each coordinate of
    ``vertices`` is off by up to ``ulps`` units in the last place of the largest one: the float resolution
    of the input where it stands, not of its extent (at 5e5 float64 resolves 1.2e-10, a millionth of a box
    scaled by 1e-4).  ``shortest``: the shortest edge, ``radius`` the R of that input.

    A vertex moves by at most delta = sqrt(3) ulps ulp(max |x|).  A tap p + h n moves by delta (p) plus
    h times the turn of n: a face normal turns by at most 2 delta / (its least height), a box face's least
    height is at least shortest / sqrt(2), and a vertex normal, the unit mean of three such, by sqrt(3) times
    that: h <= R gives R 2 sqrt(6) delta / shortest.  The tap's own rounding adds delta / 2, and the surface
    it measures to moves by delta: d is 1-Lipschitz in both.  Each of the taps' terms (h - d) / s, s = R/0.13,
    moves by that over s, weighted by 0.95^i, times the strength 3; clamping only shrinks it."""
    delta = ulps * np.sqrt(3) * np.spacing(np.abs(vertices).max())
    tap = delta * (1 + 2 * np.sqrt(6) * radius / shortest + 0.5)
    return 3 * FALLOFF_SUM * (tap + delta) / (radius / 0.13)


def disjoint(boxes) -> bool:
    for i, p in enumerate(boxes):
        for q in boxes[:i]:
            if all(abs(p[k] - q[k]) < (p[k + 3] + q[k + 3]) / 2 for k in range(3)):
                return False
    return True


def ao_of(scene: Scene, radius: float, grid: bool = False, **kw) -> np.ndarray:
    s = vertex_samples(scene)
    exact = ExactSdf(scene.vertices, scene.faces)
    field = sample_grid(exact, s.points, s.normals, radius, kw.get("taps", 5), kw.get("probes", 1)) if grid else exact
    return calc_ao(field, s.points, s.normals, radius, active=s.active, **kw).ao


@PROPS
@given(st.lists(box, min_size=1, max_size=4), st.floats(0.05, 3.0), st.integers(2, 12), st.floats(0.5, 1.0),
       st.floats(0.5, 10.0), st.booleans(), st.sampled_from([1, 5]))
def test_values_are_finite_and_in_range(boxes, radius, taps, falloff, strength, grid, probes):
    ao = ao_of(scene_of(boxes), radius, grid, taps=taps, falloff=falloff, strength=strength, probes=probes)
    assert np.isfinite(ao).all() and (ao >= 0).all() and (ao <= 1).all()


@PROPS
@given(st.lists(box, min_size=1, max_size=3), st.floats(-4, 5), st.floats(-1e6, 1e6))
# a draw that failed a fixed 1e-6 by chance (1.45e-6 here): 0.4 ulp of 524288 over s, well inside the bound
@example(boxes=[(-0.48, 0.9, 0.62, 0.5, 0.5, 0.5), (-0.28, 1.47, 0.53, 0.5, 0.5, 0.5)], log_scale=-3.97,
         offset=524288.0)
def test_scale_and_translation_leave_ao_unchanged(boxes, log_scale, offset):
    scene = scene_of(boxes)
    k = 10.0 ** log_scale
    moved = Scene(scene.vertices * k + offset, scene.normals, scene.faces, (), ROOT, "obj")
    a, b = ao_of(scene, 0.5), ao_of(moved, 0.5 * k)
    # exact SDF in float64 on centred coordinates: only the rounding of each input where it stands remains
    # (x k + offset rounds twice: 1 ulp of the largest coordinate)
    bound = rounding_bound(moved.vertices, 0.5 * k, SHORTEST * k) + rounding_bound(scene.vertices, 0.5, SHORTEST)
    assert np.abs(a - b).max() <= bound


@PROPS
@given(st.lists(box, min_size=1, max_size=3), st.integers(0, 2), st.integers(1, 3))
def test_quarter_turns_give_the_same_ao(boxes, axis, turns):
    scene = scene_of(boxes)
    rotation = trimesh.transformations.rotation_matrix(turns * np.pi / 2, np.eye(3)[axis])[:3, :3]
    turned = Scene(scene.vertices @ rotation.T, scene.normals, scene.faces, (), ROOT, "obj")
    # the turn's matrix holds cos(pi/2) = 6e-17, not 0: each turned coordinate is off by at most 2 ulps
    bound = 2 * rounding_bound(turned.vertices, 0.5, SHORTEST, ulps=2)
    assert np.abs(ao_of(scene, 0.5) - ao_of(turned, 0.5)).max() <= bound
    # the grid is axis-aligned, so a quarter turn changes only its discretisation: within its stated
    # bound, 3 * sum(0.95^i) * (cell / 2) / s with cell = R / 12 and s = R / 0.13 (twice: both bakes)
    bound = 2 * 3 * (0.95 ** np.arange(5)).sum() * (0.13 / 12 / 2)
    assert np.abs(ao_of(scene, 0.5, grid=True) - ao_of(turned, 0.5, grid=True)).max() <= bound


@PROPS
@given(st.lists(box, min_size=2, max_size=4))
def test_adding_disjoint_geometry_never_raises_ao(boxes):
    if not disjoint(boxes):
        return  # overlapping shells: a tap inside both is nearer an inner face, not the union's boundary
    before = ao_of(scene_of(boxes[:1]), 0.5)
    after = ao_of(scene_of(boxes), 0.5)[: len(before)]
    # the first box's vertices, normals and taps are the same numbers in both; a tap's distance to the
    # same face may come along another path of the tree: 4 ulps of the taps' coordinates, over s, weighted
    ulp = np.spacing(np.abs(scene_of(boxes).vertices).max() + 0.5)
    assert (after <= before + 3 * FALLOFF_SUM * 4 * ulp / (0.5 / 0.13)).all()


def test_a_grid_read_outside_its_cells_is_an_error_not_nan():
    scene = scene_of([(0, 0, 0, 1, 1, 1)])
    s = vertex_samples(scene)
    grid = sample_grid(ExactSdf(scene.vertices, scene.faces), s.points, s.normals, 0.5)
    import pytest

    with pytest.raises(ValueError, match="outside"):
        grid(s.points + 0.4 * np.array([1.0, 0.3, 0.2]))  # not where any tap was


def test_same_texture_bake_gives_the_same_bytes(tmp_path):
    for name in ("a", "b"):  # same file name: the image is named after the output
        (tmp_path / name).mkdir()
        bake(SAMPLE, tmp_path / name / "o.glb", DEFAULTS.replace(texture=64, uv="generate"))
    assert (tmp_path / "a" / "o.glb").read_bytes() == (tmp_path / "b" / "o.glb").read_bytes()


def test_a_texture_too_big_for_memory_is_refused_first(tmp_path, monkeypatch):
    from aobake.core import budget
    from aobake.core.errors import ResourceError

    monkeypatch.setattr(budget, "available_bytes", lambda: 64 << 20)  # a 64 MiB machine
    out = tmp_path / "o.glb"
    try:
        bake(SAMPLE, out, DEFAULTS.replace(texture=4096))
    except ResourceError as exc:
        message = str(exc)
    else:
        raise AssertionError("not refused")
    assert "GiB" in message and "--texture" in message
    assert not out.exists() and not list(tmp_path.iterdir())
    bake(SAMPLE, out, DEFAULTS.replace(texture=128))  # the advice's order of size fits


def _room_scene(tmp_path, with_content=True):
    from conftest import box_mesh, write_gltf

    room = box_mesh((-2, -2, -2), (2, 2, 2))
    room.invert()  # faces point inward: a room modelled from inside
    prims = [dict(vertices=room.vertices, faces=room.faces)]
    if with_content:
        crate = box_mesh((-0.5, -2, -0.5), (0.5, -1, 0.5))
        prims.append(dict(vertices=crate.vertices, faces=crate.faces))
    return write_gltf(tmp_path / "room.glb", prims)


def test_an_inside_out_shell_around_geometry_is_a_room(tmp_path):
    from aobake.io.gltf import open_document

    src = _room_scene(tmp_path)
    settings = DEFAULTS.replace(radius=0.3, encoding="attribute", method="exact")
    room = bake(src, tmp_path / "a.glb", settings)
    solid = bake(src, tmp_path / "b.glb", settings.replace(inverted="solid"))
    assert any("taken as a room" in w for w in room.warnings)
    assert not any("room" in w for w in solid.warnings) and any("probed outward" in w for w in solid.warnings)

    def crate_top(name):
        doc = open_document(tmp_path / name)
        prim = doc.gltf.meshes[1].primitives[0]
        pos = doc.accessor(prim.attributes.POSITION)
        return doc.accessor(prim.attributes._OCCLUSION).ravel()[pos[:, 1] > -1.01]

    # the crate's top in the middle of a room sees open space; inside a "solid" room it is black
    assert crate_top("a.glb").min() > 0.9
    assert crate_top("b.glb").max() == 0.0


def test_an_empty_inside_out_shell_stays_solid_and_is_probed_outward(tmp_path):
    """Its normals (from its winding) point into it: probed along them it came out black (AO 0)."""
    from aobake.io.gltf import open_document

    out = tmp_path / "o.glb"
    report = bake(_room_scene(tmp_path, with_content=False), out, DEFAULTS.replace(encoding="attribute"))
    assert not any("room" in w for w in report.warnings)
    assert any("solid wound inside-out" in w and "probed outward" in w for w in report.warnings)
    doc = open_document(out)
    assert doc.accessor(doc.gltf.meshes[0].primitives[0].attributes._OCCLUSION).min() > 1 - 1e-6  # float32 distances


def test_walls_thinner_than_a_cell_are_reported(tmp_path):
    from conftest import box_mesh, write_gltf

    floor = box_mesh((-1, -0.2, -1), (1, 0, 1))

    def baked(lo, hi, name):
        pane = box_mesh((-1.5, lo, -1.5), (1.5, hi, 1.5))  # a pane over the floor; the tap at h = 0.07 is in it
        src = write_gltf(tmp_path / f"{name}.glb", [dict(vertices=floor.vertices, faces=floor.faces),
                                                    dict(vertices=pane.vertices, faces=pane.faces)])
        return bake(src, tmp_path / f"{name}_ao.glb", DEFAULTS.replace(radius=0.13, texture=64, method="grid"))

    thin = baked(0.069, 0.071, "thin")  # 2 mm against a cell of 10.8 mm, between two grid nodes
    assert any("thinner than a grid cell" in w and "--cell-ratio" in w for w in thin.warnings), thin.warnings
    import re

    count = int(re.search(r"about ([\d,]+) taps", " ".join(thin.warnings)).group(1).replace(",", ""))
    assert 0 < count <= thin.counts["samples"] * 5  # the count, not just a share
    thick = baked(0.05, 0.09, "thick")
    assert not any("thinner than a grid cell" in w for w in thick.warnings), thick.warnings


def test_touching_bodies_one_ulp_apart_merge_the_same_anywhere():
    """Found by the property above: two boxes whose faces are 1 ulp apart at the origin coincide 4 units
    away, and exact-equality merging of positions gave their vertices other normals there."""
    boxes = [(0.0, 0.0, 0.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 1.0, 1.0, 1.0), (0.0, 0.0, 1.0, 1.0, 1.0, 1.0000000000000007)]
    scene = scene_of(boxes)
    moved = Scene(scene.vertices + 4.0, scene.normals, scene.faces, (), ROOT, "obj")
    assert np.abs(ao_of(scene, 0.5) - ao_of(moved, 0.5)).max() <= 1e-6


def test_the_thin_wall_check_searches_only_taps_near_a_surface(tmp_path, monkeypatch):
    """The thin-wall share is the same when the taps the grid reads far from every surface are skipped
    (no surface crosses their cells) as when every tap is searched: a thin pane, an open CAD shell, a game
    scene; the skip takes most of the searches."""
    from conftest import box_mesh, write_gltf

    from aobake.fields import grid as grid_module
    from aobake.fields.build import build_field
    from aobake.io.load import load_scene
    from aobake.sampling.vertices import vertex_samples as samples_of
    from aobake.geometry.taps import pattern_heights

    floor = box_mesh((-1, -0.2, -1), (1, 0, 1))
    pane = box_mesh((-1.5, 0.069, -1.5), (1.5, 0.071, 1.5))
    thin = write_gltf(tmp_path / "thin.glb", [dict(vertices=floor.vertices, faces=floor.faces),
                                              dict(vertices=pane.vertices, faces=pane.faces)])
    searched = []
    clear = grid_module.CLEAR_CELLS
    real = ExactSdf.unsigned_band
    monkeypatch.setattr(ExactSdf, "unsigned_band", lambda self, p, *a, **k: searched.append(len(p)) or real(self, p, *a, **k))
    for path, radius in [(thin, 0.13), (ROOT.parent / "shared" / "assets" / "ADIS16480.STL", None),
                         (ROOT.parent / "shared" / "assets" / "CesiumMilkTruck.glb", None)]:
        scene = load_scene(path)
        samples = samples_of(scene)
        settings = DEFAULTS.replace(method="grid", radius=radius)
        r = radius if radius is not None else settings.radius_fraction * scene.diagonal
        occlusion = build_field(scene, samples, r, settings)
        heights = pattern_heights(r, settings)
        args = (occlusion.exact, occlusion.field, samples.points, samples.normals, heights)
        searched.clear()
        skipping = grid_module.thin_wall_share(*args)
        skipped_count = sum(searched)
        monkeypatch.setattr(grid_module, "CLEAR_CELLS", np.inf)
        searched.clear()
        every = grid_module.thin_wall_share(*args)
        monkeypatch.setattr(grid_module, "CLEAR_CELLS", clear)
        assert skipping == every, path
        assert skipped_count < sum(searched), path
        if path == thin:
            assert every > 0
