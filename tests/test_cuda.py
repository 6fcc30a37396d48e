"""The CUDA backend (``--device cuda``): against the CPU path wherever a GPU and CuPy are found; everywhere,
a ``--device cuda`` that can't run fails cleanly and ``auto`` falls back to the CPU."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from aobake.backends import backend
from aobake.backends.cuda import cuda_unavailable
from aobake.core.errors import SettingsError
from aobake.core.settings import DEFAULTS
from aobake.io.load import load_scene
from aobake.pipeline import compute_ao
from aobake.tools.cli import main

from conftest import ROOT, asset

MISSING = cuda_unavailable()
gpu = pytest.mark.usefixtures("gpu_or_emulated")  # on a GPU where there is one, else its kernels on the CPU


@pytest.fixture(scope="session")
def kernels_on_cpu(tmp_path_factory):
    import cuda_emulation

    return cuda_emulation.build(tmp_path_factory.mktemp("cuda"))


@pytest.fixture
def gpu_or_emulated(request, monkeypatch):
    """"gpu" where CuPy finds one; else "emulated": the CUDA kernels compiled for the CPU and run one thread
    after another (tests/cuda_emulation.py), so CI checks them too; else the test skips, saying why."""
    if MISSING is None:
        return "gpu"
    import cuda_emulation

    why = cuda_emulation.unavailable()
    if why:
        pytest.skip(f"no CUDA here ({MISSING}), and {why}")
    cuda_emulation.install(monkeypatch, request.getfixturevalue("kernels_on_cpu"))
    return "emulated"


@pytest.mark.skipif(MISSING is None, reason="a CUDA GPU is here: --device cuda runs")
def test_device_cuda_without_a_gpu_fails_cleanly_and_auto_falls_back(tmp_path):
    out = tmp_path / "o.glb"
    result = CliRunner().invoke(main, ["bake", str(ROOT / "samples" / "blocks.glb"), str(out), "--device", "cuda"])
    assert result.exit_code == 2 and "--device cuda can't run here" in result.output and MISSING in result.output
    assert not out.exists()
    with pytest.raises(SettingsError, match="aobake\\[cuda\\]|CUDA"):
        backend("cuda")
    assert backend("auto").name == "cpu"
    result = CliRunner().invoke(main, ["bake", str(ROOT / "samples" / "blocks.glb"), str(out), "-v"])
    assert result.exit_code == 0 and "device: cpu (--device auto)" in result.output


@gpu
def test_a_gpu_bake_names_what_it_leaves_to_the_cpu(tmp_path):
    """``--device cuda`` says on one line which of the bake's features ran on the CPU (``CudaBackend.on_cpu``),
    verbose or not; a bake with none says nothing."""
    blocks = str(ROOT / "samples" / "blocks.glb")
    result = CliRunner().invoke(main, ["bake", blocks, str(tmp_path / "a.glb"), "--device", "cuda",
                                       "--maps", "ao,thickness", "--vertex-fit", "least-squares"])
    assert result.exit_code == 0, result.output
    line = [text for text in result.output.splitlines() if text.strip().startswith("on the CPU")]
    assert line == ["  on the CPU with --device cuda: the least-squares vertex fit, the thickness"]
    result = CliRunner().invoke(main, ["bake", blocks, str(tmp_path / "b.glb"), "--device", "cuda", "-v",
                                       "--vertex-fit", "point"])
    assert result.exit_code == 0 and "device: cuda" in result.output and "on the CPU" not in result.output


@gpu
def test_gpu_closest_points_match_fcpw():
    from aobake.backends.cuda_kernels import GpuClosest
    from aobake.geometry.closest import ClosestPoints

    scene = load_scene(asset("stanford-bunny.obj"))
    v = scene.vertices - scene.bounds.mean(axis=0)
    rng = np.random.default_rng(2)
    near = v[rng.integers(0, len(v), 200_000)] + rng.normal(0, 0.01, (200_000, 3))
    limit = 0.02
    cpu = ClosestPoints(v, scene.faces).query(near, limit)
    gpu_d = GpuClosest(v, scene.faces).query(near, limit)
    both = np.isfinite(cpu) & np.isfinite(gpu_d)
    assert (np.isfinite(cpu) == np.isfinite(gpu_d)).mean() > 0.9999  # (float32 at the bound itself)
    assert np.abs(cpu[both] - gpu_d[both]).max() < 2e-6  # float32 on centred coordinates, both


@gpu
@pytest.mark.parametrize("name", ["stanford-bunny.obj", "CesiumMilkTruck.glb"])
def test_gpu_winding_numbers_match_libigl(name):
    """The GPU's first-order winding numbers against libigl's at its accuracy 4, near the surface (a grid's
    nodes) and through the box: within the errors ``GpuWinding`` states, and the field's signs equal
    wherever the winding number is not within 0.05 of 1/2 (the truck's open shells have such points)."""
    import igl

    from aobake.backends.cuda_kernels import GpuWinding
    from aobake.fields.exact import ExactSdf

    scene = load_scene(asset(name))
    v = np.ascontiguousarray(scene.vertices - scene.bounds.mean(axis=0))
    f = np.ascontiguousarray(scene.faces, np.int64)
    rng = np.random.default_rng(3)
    tri = v[f[rng.integers(0, len(f), 40_000)]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-300
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    near = (tri * rng.dirichlet([1, 1, 1], len(tri))[:, :, None]).sum(axis=1)
    near += normal * rng.uniform(-0.05, 0.05, (len(tri), 1)) * size
    points = np.ascontiguousarray(np.vstack([near, v.min(axis=0) + rng.random((10_000, 3)) * (v.max(axis=0) - v.min(axis=0))]))
    reference = igl.FastWindingNumberBVH()
    reference.init(v, f)
    want = reference.winding_number(points, 4.0)
    tree = GpuWinding(v, f)
    assert np.abs(tree.winding_number(points, 1.0) - want).max() < 0.1
    assert np.abs(tree.winding_number(points, 2.0) - want).max() < 0.02
    cpu, on_gpu = ExactSdf(v, f), ExactSdf(v, f, winding=GpuWinding)
    clear = np.abs(np.abs(want) - 0.5) > 0.05
    assert (cpu.sign(points)[clear] == on_gpu.sign(points)[clear]).all()


@gpu
@pytest.mark.parametrize("name, changes", [("stanford-bunny.obj", {}), ("CesiumMilkTruck.glb", {}),
                                           ("CesiumMilkTruck.glb", {"texture": 256}),
                                           ("CesiumMilkTruck.glb", {"method": "cones"}),
                                           ("CesiumMilkTruck.glb", {"method": "grid", "probes": 5})])
def test_gpu_bakes_equal_the_cpu_path(name, changes):
    """Without the hidden samples' rays (``--hidden-rays 0``: their test is below), the GPU's bake is the
    CPU's within float32 rounding of the band distances."""
    scene = load_scene(asset(name))
    changes = dict(changes, hidden_rays=0)
    cpu = compute_ao(scene, DEFAULTS.replace(device="cpu", **changes))
    gpu_bake = compute_ao(scene, DEFAULTS.replace(device="cuda", **changes))
    assert gpu_bake.report.counts["device"] == "cuda" and cpu.report.counts["device"] == "cpu"
    if changes.get("texture"):
        for a, b in zip(cpu.images, gpu_bake.images):
            assert (a.covered == b.covered).all()
            assert np.abs(a.values - b.values).max() < 2e-3
    else:
        assert np.abs(cpu.vertex_ao - gpu_bake.vertex_ao).max() < 2e-3  # band distances: float32 both ways
        assert np.abs(cpu.vertex_ao - gpu_bake.vertex_ao).mean() < 1e-5


@gpu
@pytest.mark.parametrize("changes", [{}, {"texture": 256}])
def test_gpu_hidden_samples_agree_with_embree(changes):
    """The samples a field can't see, screened, found and ray traced on the GPU (``GpuRays``) against the
    CPU's (``EmbreeRays``), on the truck (parts sunk into others, chart rims): the same screen (the grid's
    arithmetic), nearly the same samples hidden (a ray along the normal that grazes an edge or starts in a
    face may meet another first face: float32 Moller-Trumbore against Embree's test), and at the samples
    both find, the same rays (one hash of the sample's key): their shares differ only where a ray grazes a
    face, as the rays start within a hair of the part they are hidden in."""
    import dataclasses

    from aobake.backends.cpu import CpuBackend
    from aobake.backends.cuda import GpuRays
    from aobake.estimators.raytrace import lift_directions, point_keys
    from aobake.estimators.stage import EmbreeRays
    from aobake.geometry.taps import tap_heights
    from aobake.pipeline import resolve_radius
    from aobake.sampling.texels import texel_samples
    from aobake.sampling.uv import plan_uvs
    from aobake.sampling.vertices import vertex_samples

    scene = load_scene(asset("CesiumMilkTruck.glb"))
    settings = DEFAULTS.replace(device="cpu", **changes)
    radius = resolve_radius(settings, scene)
    samples = vertex_samples(scene)
    if settings.texture:
        samples = texel_samples(scene, plan_uvs(scene, settings), samples.normals, settings.supersample).samples
    occlusion = CpuBackend().build_field(scene, samples, radius, settings)
    if occlusion.normals is not None:
        samples = dataclasses.replace(samples, normals=occlusion.normals)
    first = float(tap_heights(radius, settings.taps)[0])
    cpu, gpu_rays = EmbreeRays(occlusion), GpuRays(occlusion.vertices, occlusion.occluders)
    screened = cpu.screen(occlusion.field, samples, first)
    assert (gpu_rays.screen(occlusion.field, samples, first) == screened).all()
    found = {name: t.hidden(samples.points, samples.normals, screened, radius, first)
             for name, t in (("cpu", cpu), ("gpu", gpu_rays))}
    both = np.intersect1d(found["cpu"], found["gpu"])
    assert len(both) > 100 and len(both) > 0.9 * max(len(found["cpu"]), len(found["gpu"]))
    lift = lift_directions(samples)[both]
    rays = 16 if settings.texture else 64
    keys = point_keys(samples.points[both], occlusion.vertices)
    ao = [t.traced(samples.points[both], samples.normals[both], radius, rays, lift, keys, True)
          for t in (cpu, gpu_rays)]
    assert np.abs(ao[0].ao - ao[1].ao).mean() < 0.03 and abs(ao[0].ao.mean() - ao[1].ao.mean()) < 0.02
    assert np.mean(np.einsum("ni,ni->n", ao[0].bent, ao[1].bent) > 0.9) > 0.9


@gpu
def test_the_gpu_screen_reads_the_grids_as_the_cpu():
    """The hidden samples' screen (the grid's first read) on the GPU: the CPU's candidates exactly, through
    an ``SdfGrid`` and through a ``GridPair`` (the taps its main grid lacks read from the extra one)."""
    from aobake.backends.cuda import GpuRays
    from aobake.estimators.stage import _candidates
    from aobake.fields.exact import ExactSdf
    from aobake.fields.grid import GridPair, sample_grid
    from aobake.sampling.vertices import vertex_samples

    scene = load_scene(asset("spot/spot_triangulated.obj"))
    samples = vertex_samples(scene)
    radius = 0.1 * scene.diagonal
    exact = ExactSdf(scene.vertices, scene.faces)
    half = np.arange(len(samples.points)) % 2 == 0
    main = sample_grid(exact, samples.points[half], samples.normals[half], radius)
    pair = GridPair(main, sample_grid(exact, samples.points[~half], samples.normals[~half], radius))
    rays = GpuRays(scene.vertices, scene.faces)
    for field, first in ((sample_grid(exact, samples.points, samples.normals, radius), radius / 13),
                         (pair, radius / 13), (pair, radius / 3)):
        want = _candidates(field, samples, first)
        assert 0 < want.sum() < len(want) and (rays.screen(field, samples, first) == want).all()


@gpu
def test_gpu_rays_agree_with_embree_within_noise():
    scene = load_scene(asset("CesiumMilkTruck.glb"))
    settings = DEFAULTS.replace(method="raytrace", rays=256)
    cpu = compute_ao(scene, settings.replace(device="cpu")).vertex_ao
    gpu_ao = compute_ao(scene, settings.replace(device="cuda")).vertex_ao
    pooled = (cpu + gpu_ao) / 2  # two independent 256-ray estimates of one share: the pooled proportion's
    noise = np.sqrt(2 * pooled * (1 - pooled) / 256)  # noise (an estimate of 0 or 1 alone says no noise)
    assert abs(cpu.mean() - gpu_ao.mean()) < 0.005
    assert np.mean(np.abs(cpu - gpu_ao) < 4 * noise + 1e-9) > 0.99
    assert (compute_ao(scene, settings.replace(device="cuda")).vertex_ao == gpu_ao).all()  # deterministic


@gpu
def test_the_samples_arrays_cross_to_the_card_once():
    """``resident``: the same float64 array gives the same device copy while it lives; its copy goes with it;
    another dtype is copied each time."""
    from aobake.backends import cuda_kernels

    points = np.random.default_rng(5).random((1000, 3))
    first = cuda_kernels.resident(points)
    assert cuda_kernels.resident(points) is first and id(points) in cuda_kernels._RESIDENT
    assert cuda_kernels.resident(points.astype(np.float32)) is not first
    key = id(points)
    del points, first
    assert key not in cuda_kernels._RESIDENT


@gpu
def test_the_gpu_solves_the_seams_stitch_as_scipy(gpu_or_emulated):
    """The seams' least squares (``sampling.seams.least_squares``) solved by cupyx on the GPU: the CPU's
    answer within the conjugate gradients' stop, on the stitch of the truck's 512^2 map."""
    if gpu_or_emulated == "emulated":
        pytest.skip("cupyx's sparse solver needs a GPU (the emulation stands in for CuPy's arrays alone)")
    import scipy.sparse

    from aobake.backends.cuda import gpu_seam_solve
    from aobake.io.image import bilinear_taps
    from aobake.sampling.seams import least_squares
    from aobake.sampling.texels import texel_samples
    from aobake.sampling.uv import plan_uvs
    from aobake.sampling.vertices import vertex_samples

    scene = load_scene(asset("CesiumMilkTruck.glb"))
    settings = DEFAULTS.replace(texture=512)
    plan = plan_uvs(scene, settings)
    texels = texel_samples(scene, plan, vertex_samples(scene).normals, settings.supersample)
    uv = texels.seams.uv[texels.seams.image == 0]
    assert len(uv) > 1000
    rows, cols, weights = [], [], []
    for side, sign in ((0, 1.0), (1, -1.0)):
        texel, weight = bilinear_taps(uv[:, side], 512, 512, False)
        rows.append(np.repeat(np.arange(len(uv)), 4))
        cols.append(texel.ravel())
        weights.append(sign * weight.ravel())
    used, local = np.unique(np.concatenate(cols), return_inverse=True)
    c = scipy.sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), local)), shape=(len(uv), len(used)))
    x0 = np.random.default_rng(4).random(len(used))
    cpu, on_gpu = least_squares(c, x0), gpu_seam_solve(c, x0)
    assert np.abs(cpu - x0).max() > 0.05  # (the stitch moves texels)
    assert np.abs(cpu - on_gpu).max() < 0.01 and np.abs(cpu - on_gpu).mean() < 1e-3


@gpu
def test_a_card_too_small_is_a_clear_error(gpu_or_emulated):
    if gpu_or_emulated == "emulated":
        pytest.skip("a card's memory limit needs a GPU (the emulated kernels run in host memory)")
    import cupy

    from aobake.core.errors import ResourceError

    pool = cupy.get_default_memory_pool()
    pool.free_all_blocks()
    pool.set_limit(size=1 << 20)  # a 1 MiB "card"
    try:
        with pytest.raises(ResourceError, match="GPU ran out of memory.*--device cpu"):
            compute_ao(asset("CesiumMilkTruck.glb"), DEFAULTS.replace(device="cuda", texture=512))
    finally:
        pool.set_limit(size=0)


@gpu
@pytest.mark.parametrize("method", ["cones", "auto", "raytrace"])
def test_gpu_bakes_make_the_maps_the_cpu_makes(method):
    scene = load_scene(asset("spot/spot_triangulated.obj"))
    settings = DEFAULTS.replace(method=method, maps=("ao", "bent-normal", "thickness"), vertex_fit="point",
                                **({"rays": 64} if method == "raytrace" else {}))
    cpu = compute_ao(scene, settings.replace(device="cpu"))
    gpu_bake = compute_ao(scene, settings.replace(device="cuda"))
    assert gpu_bake.report.counts["device"] == "cuda"
    cos = np.einsum("ni,ni->n", cpu.vertex_bent, gpu_bake.vertex_bent)[scene.used]
    # the cones read the GPU's grid (float32 band distances); the GPU ray tracer's bent normals are Embree's
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).mean() < (1e-6 if method == "raytrace" else 0.5)
    # raytrace: rays on the CPU both ways; the others read spot's thickness from the field (one closed solid),
    # the GPU's grid with float32 band distances
    assert np.abs(cpu.vertex_thickness - gpu_bake.vertex_thickness).max() < (1e-9 if method == "raytrace" else 1e-6)
