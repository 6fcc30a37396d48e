"""Chart rims and hidden samples: what a sample no field can see holds, for every estimator
(aobake/estimators/stage.py), measured against the ray tracer on the same samples and layouts."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import aobake
from aobake.sampling.vertices import vertex_samples
from aobake.tools.seams import seam_reads

from conftest import box_mesh

FIELD_METHODS = ["auto", "grid", "exact", "cones"]


def _write(mesh, tmp_path, name="m.ply"):
    out = tmp_path / name
    mesh.export(out)
    return out


@pytest.fixture(scope="module")
def sunk_and_under(tmp_path_factory):
    """A box sunk into another (its vertices inside the big box: rays escape beyond R, so not black) and a
    thin plate hovering a hair above a floor (vertices under it: the field's first read lies past the plate)."""
    big = box_mesh((0, 0.05, 0), (1, 1, 1))  # (off the floor: faces coincident with it hide nothing)
    sunk = box_mesh((0.8, 0.3, 0.3), (1.3, 0.6, 0.6))
    floor = box_mesh((-1, -0.2, -1), (3, 0, 2))
    floor = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(floor.vertices, floor.faces, 0.1))
    plate = box_mesh((1.6, 0.002, -0.4), (2.4, 0.012, 0.4))
    path = _write(trimesh.util.concatenate([big, sunk, floor, plate]), tmp_path_factory.mktemp("hidden"))
    rays = aobake.compute_ao(path, method="raytrace", rays=1024, radius=0.5)
    v = rays.scene.vertices
    inside = (np.abs(v[:, 0] - 0.8) < 1e-6) & (v[:, 1] > 0.29) & (v[:, 1] < 0.61)
    under = (np.abs(v[:, 1]) < 1e-6) & (v[:, 0] > 1.7) & (v[:, 0] < 2.3) & (np.abs(v[:, 2]) < 0.3)
    assert inside.sum() >= 4 and under.sum() >= 4
    return path, rays, inside, under


@pytest.mark.parametrize("method", FIELD_METHODS)
def test_samples_hidden_from_the_field_get_the_ray_tracers_answer(sunk_and_under, method):
    """Inside another solid and under a layer, every estimator that reads a field gives what the ray
    tracer gives, counted in the report; with --hidden-rays 0 (the field alone: 0 inside a solid, clear
    past the plate) it does not."""
    path, rays, inside, under = sunk_and_under
    baked = aobake.compute_ao(path, method=method, radius=0.5, hidden_rays=64)
    alone = aobake.compute_ao(path, method=method, radius=0.5, hidden_rays=0)
    for where in (inside, under):
        # the same answer up to both ray tracers' noise, on the mean of the m samples: a share of n rays (the
        # stratified no noisier than plain) is off by sigma <= 1/(2 sqrt(n)), its mean by that over sqrt(m);
        # 4 sigma of both (64 and 1024 rays).  One sample alone at 64 rays is off by up to 0.25 at 4 sigma:
        # a fixed 0.12 per sample held by the luck of the draw (2 sigma), and failed on a new draw
        m = int(where.sum())
        bound = 4 * sum(1 / (2 * np.sqrt(n * m)) for n in (64, 1024))
        assert abs(baked.vertex_ao[where].mean() - rays.vertex_ao[where].mean()) <= bound
    assert rays.vertex_ao[under].max() < 0.2 and alone.vertex_ao[under].min() > 0.5
    if method != "cones":  # (the cones' visibility of a tap inside a solid is 0 too, but its other cones' not)
        assert np.abs(alone.vertex_ao[inside] - rays.vertex_ao[inside]).mean() > 0.15
    assert baked.report.counts["hidden_samples_ray_traced"] >= inside.sum() + under.sum()
    assert alone.report.counts["hidden_samples_ray_traced"] == 0


def test_the_default_bake_rays_hidden_samples_and_the_ray_tracer_needs_none(sunk_and_under):
    path, rays, inside, under = sunk_and_under
    default = aobake.compute_ao(path, radius=0.5)
    assert default.report.settings["hidden_rays"] is None  # auto: 64 rays a vertex
    assert default.report.counts["field_evaluations"] >= 64 * (inside.sum() + under.sum())
    assert default.report.counts["hidden_samples_ray_traced"] >= inside.sum() + under.sum()
    assert np.abs(default.vertex_ao[under] - rays.vertex_ao[under]).max() < 0.2
    assert rays.report.counts["hidden_samples_ray_traced"] == 0


# -- seams as a viewer reads them (aobake/sampling/seams.py stitches the smooth ones) -------------------

SMOOTH = [("spot/spot_triangulated.obj", {}), ("spot/spot_triangulated.obj", {"uv": "generate"}),
          ("Duck.glb", {}), ("WaterBottle/PF_WaterBottle_MR.gltf", {}), ("bunny.ply", {})]


@pytest.mark.parametrize("name,extra", SMOOTH, ids=[f"{n}{'-generated' if e else ''}" for n, e in SMOOTH])
def test_smooth_seams_read_the_same_from_both_sides(name, extra):
    """The scans' and one-piece props' UV seams, read bilinearly from both sides at the same surface
    points (not those the stitching enforced): a mean difference of at most 0.005 and, but for the scan's
    texels under a fold of its own surface (bunny.ply: 567 texels a hair under another sheet, ray traced
    to their 0.5 beside calcAO's 0.87), none over 0.1.  Without the stitching, spot's seams differ by
    0.009 on average and up to 0.13."""
    from conftest import asset

    baked = aobake.compute_ao(asset(name), texture=512, existing_occlusion="replace", **extra)
    seams = seam_reads(baked.scene, baked.plan, vertex_samples(baked.scene).normals)
    assert seams.smooth.sum() > 300
    sides = seams.read(baked.images, baked.plan)[seams.smooth]
    gap = np.abs(sides[:, 0] - sides[:, 1])
    assert gap.mean() <= 0.005
    assert gap.max() <= (0.15 if name == "bunny.ply" else 0.1)


def test_stitching_moves_only_the_texels_under_seams():
    """The stitched map differs from the plain one only at texels a seam read touches (within a texel of
    a seam), and there by little; the interior is the bake's."""
    from aobake.sampling.seams import stitched

    rng = np.random.default_rng(3)
    values = rng.random((64, 64)).astype(np.float32)
    uv = np.stack([np.column_stack([np.full(40, 10.5 / 64), np.linspace(0.2, 0.8, 40)]),
                   np.column_stack([np.full(40, 40.5 / 64), np.linspace(0.2, 0.8, 40)])], axis=1)
    out = stitched(values, uv, repeat=False)
    moved = np.argwhere(out != values)
    assert len(moved) and set(np.unique(moved[:, 1])) <= {9, 10, 11, 39, 40, 41}
    from aobake.io.image import bilinear
    before = np.abs(bilinear(values, uv[:, 0], False) - bilinear(values, uv[:, 1], False)).mean()
    after = np.abs(bilinear(out, uv[:, 0], False) - bilinear(out, uv[:, 1], False)).mean()
    assert before > 0.1 and after < 0.02


def test_hidden_rays_is_refused_with_the_ray_tracer(tmp_path):
    from click.testing import CliRunner

    from aobake.tools.cli import main
    from conftest import ROOT

    out = tmp_path / "x.glb"
    done = CliRunner().invoke(main, ["bake", str(ROOT / "samples" / "blocks.glb"), str(out), "--method", "raytrace",
                                     "--hidden-rays", "8"])
    assert done.exit_code == 2 and "--hidden-rays is for" in done.output and not out.exists()
