"""Deferred kernels: a small vertex bake never starts numba, and the numpy paths it takes instead give the
kernels' results bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from contextlib import contextmanager

import numpy as np
import pytest

from aobake.core import jit
from aobake.core.jit import SMALL, use_kernel
from aobake.geometry.bounds import row_bounds
from aobake.io.scene import _cross_kernel
from aobake.fields.grid import _cells_of_taps, _mark_cells_of_taps, _tap_keys

from conftest import ROOT, asset


@contextmanager
def as_before_numba():
    """The paths a process takes before numba has started: ``use_kernel`` by ``SMALL`` alone."""
    started, jit._started = jit._started, False
    try:
        yield
    finally:
        jit._started = started or jit._started


def test_kernels_run_from_small_rows_on_or_once_numba_has_started():
    with as_before_numba():
        assert not use_kernel(SMALL - 1) and use_kernel(SMALL)
    code = ("import numpy as np; from aobake.core.jit import use_kernel; from aobake.io.scene import _cross_kernel; "
            "before = use_kernel(1); out = np.empty((1, 3)); "
            "_cross_kernel(np.eye(3), np.array([[0, 1, 2]]), out); "  # a kernel is called: numba starts
            "print(before, use_kernel(1), out.tolist())")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "True", "[[1.0,", "1.0,", "1.0]]"], done.stdout + done.stderr


@pytest.mark.parametrize("name, method, field", [("spot/spot_triangulated.obj", "auto", "taps"),
                                                ("alligator.obj", "auto", "taps"), ("alligator.obj", "grid", "grid")])
def test_a_small_vertex_bake_never_imports_numba(name, method, field, tmp_path):
    out = tmp_path / "out.glb"  # (auto takes the exact taps for the cow and the alligator's sheet: its grid's
    code = ("import json, sys, aobake; "  # 15k nodes and thin-wall check's 16k exact reads cost more than 16k taps)
            f"r = aobake.bake({str(asset(name))!r}, {str(out)!r}, method={method!r}); "
            "print(json.dumps([('numba' in sys.modules), r.counts['samples'], r.counts.get('tap_field', False)]))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    numba_loaded, samples, taps = json.loads(done.stdout.strip().splitlines()[-1])
    assert samples > 0 and out.exists() and taps == (field == "taps")
    assert not numba_loaded


def test_a_texture_bake_does_import_it(tmp_path):
    code = ("import sys, aobake; "
            f"aobake.bake({str(asset('Duck.glb'))!r}, {str(tmp_path / 'duck.glb')!r}, texture=64); "
            "print('numba' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip().splitlines()[-1] == "True"  # the check above can fail


def test_numpy_cross_products_equal_the_kernels():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-4, 5, size=(500, 1))
    f = rng.integers(0, 500, size=(2000, 3))
    a = v[f[:, 0]]
    expected = np.cross(v[f[:, 1]] - a, v[f[:, 2]] - a)
    out = np.empty((len(f), 3))
    _cross_kernel(v, f, out)
    assert np.array_equal(out, expected)


def test_numpy_corner_sums_equal_the_kernels():
    # sampling.vertices.face_area_normals: np.bincount's sums and the kernel's, bit for bit
    from aobake.sampling.vertices import _add_corners

    rng = np.random.default_rng(5)
    f = rng.integers(0, 300, size=(2000, 3))
    cross = rng.normal(size=(2000, 3)) * 10.0 ** rng.integers(-6, 6, size=(2000, 1))
    group = rng.integers(0, 120, size=300)
    expected = np.zeros((120, 3))
    for axis in range(3):
        expected[:, axis] = np.bincount(group[f].ravel(), weights=np.repeat(cross[:, axis], 3), minlength=120)
    out = np.zeros((120, 3))
    _add_corners(group, f, cross, out)
    assert np.array_equal(out, expected)


@pytest.mark.parametrize("rays", [16, 12])  # (a square: stratified; not: plain)
def test_numpy_ray_directions_equal_the_kernels(rays):
    # the hidden samples' rays of a small bake: hashed uniforms and cosine directions without numba
    from aobake.estimators import raytrace

    rng = np.random.default_rng(7)
    keys = rng.integers(0, 1 << 40, size=300)
    got, want = [np.empty((300, rays)) for _ in range(2)], [np.empty((300, rays)) for _ in range(2)]
    raytrace._hash_uniforms_numpy(keys, np.uint64(11), *got)
    raytrace._hash_uniforms(keys, np.uint64(11), *want)
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    normals = rng.normal(size=(300, 3))
    normals[:50] = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0], [0.95, 0.3, 0.0], [-0.9, 0.0, 0.43]] * 10
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    side = int(np.sqrt(rays)) if int(np.sqrt(rays)) ** 2 == rays else 0
    out = [np.empty((300, rays, 3), np.float32) for _ in range(2)]
    raytrace._cosine_numpy(normals, *got, side, out[0])
    raytrace._cosine_kernel(normals, *got, side, out[1])
    assert np.array_equal(out[0], out[1])


def test_groups_of_equal_rows_are_the_rows_partition():
    # the hash sort and its lexsort fallback (two rows of one hash) group rows exactly as they compare
    from aobake.sampling import vertices

    rng = np.random.default_rng(6)
    rows = rng.integers(0, 40, size=(5000, 3)).astype(np.float64)
    rows[rng.random(5000) < 0.2, 1] = -0.0  # equal to 0.0
    _, expected = np.unique(np.where(rows == 0, 0.0, rows), axis=0, return_inverse=True)
    for hashes in (vertices._row_hashes, lambda r: np.zeros(len(r), np.uint64)):
        saved, vertices._row_hashes = vertices._row_hashes, hashes
        try:
            got = vertices.groups_of_equal_rows(rows)
        finally:
            vertices._row_hashes = saved
        pairs = set(zip(got.tolist(), expected.ravel().tolist()))
        assert len(pairs) == len(set(got.tolist())) == len(set(expected.ravel().tolist()))


def test_numpy_tap_cells_equal_the_kernels():
    rng = np.random.default_rng(4)
    points = rng.uniform(-3, 3, size=(4000, 3))
    normals = rng.normal(size=(4000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    heights = np.array([0.01, 0.04, 0.07, 0.1, 0.13]) / 0.13 * 0.7
    center, cell = np.array([0.1, -0.2, 0.3]), 0.7 / 12
    origin = np.floor((points.min(axis=0) - center - 1) / cell) * cell - cell
    shape = tuple(int(s) for s in np.floor((points.max(axis=0) - center + 1 - origin) / cell) + 3)
    on_planes = center + origin + cell * rng.integers(10, 40, size=(1000, 3))  # taps on cell boundaries
    points[:1000] = on_planes
    normals[:1000] = np.eye(3)[rng.integers(0, 3, 1000)]
    heights[:3] = cell * np.array([1.0, 2.0, 3.0])
    keys = np.empty(len(points) * len(heights), np.int64)
    _tap_keys(points, normals, heights, center, origin, cell, np.asarray(shape, np.int64), keys)
    with as_before_numba():
        assert np.array_equal(_cells_of_taps(points, normals, heights, center, origin, cell, shape), keys)
    # marking the cells of the taps (the kernel's path: over SMALL taps) marks exactly these keys
    many = -(-SMALL // keys.size) + 1
    mark = np.zeros(int(np.prod(shape)), bool)
    _mark_cells_of_taps(np.tile(points, (many, 1)), np.tile(normals, (many, 1)), heights, center, origin, cell,
                        shape, mark)
    assert np.array_equal(np.flatnonzero(mark), np.unique(keys))


def test_numpy_frame_directions_equal_the_kernels():
    """Field thickness's directions (``geometry.taps.frame_direction``): the grid's marks and the kernel's reads
    place their taps with them, so both paths must give the same bits (normals near the x axis included)."""
    from aobake.geometry.taps import _frame_directions, frame_direction, thickness_set

    rng = np.random.default_rng(5)
    normals = rng.normal(size=(3000, 3))
    normals[:500] = [1.0, 0.0, 0.0] + 0.2 * rng.normal(size=(500, 3))  # (the frame's switch at |n_x| = 0.9)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for axis in thickness_set(9)[0]:
        kernel = np.empty((len(normals), 3))
        _frame_directions(normals, *(float(v) for v in axis), kernel)
        with as_before_numba():
            assert np.array_equal(frame_direction(normals, axis), kernel)


def test_a_small_vertex_bake_with_thickness_never_imports_numba(tmp_path):
    code = ("import sys, aobake; "  # (field thickness through the exact taps: the numpy walk)
            f"aobake.bake({str(asset('spot/spot_triangulated.obj'))!r}, {str(tmp_path / 'spot.glb')!r}, "
            "maps=('ao', 'thickness')); print('numba' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip().splitlines()[-1] == "False"


@pytest.mark.parametrize("odd", [None, np.nan, np.inf, -np.inf])
def test_row_bounds_equal_numpys_min_and_max(odd):
    rng = np.random.default_rng(11)
    for rows in (SMALL + 7, 1000):  # the kernel's path, and numpy's
        points = rng.normal(size=(rows, 3)) * [1.0, 1e6, 1e-6] + [0.0, -3e5, 7.0]
        if odd is not None:
            points[rows // 3, 1] = odd
        want = np.stack([points.min(axis=0), points.max(axis=0)])
        with as_before_numba():
            assert np.array_equal(row_bounds(points), want, equal_nan=True)
    # a column's extremes in the last rows of the last block
    points = np.zeros((SMALL * 3 + 1, 3))
    points[-1] = [-1.0, 2.0, 3.0]
    assert np.array_equal(row_bounds(points), [[-1, 0, 0], [0, 2, 3]])


FAULTS = """
import resource, sys
import numpy as np
import pytest
from aobake.core.budget import keep_freed_memory
kept = keep_freed_memory() if sys.argv[1] == "keep" else None
a = np.ones(1 << 23); del a               # 64 MiB, touched, freed
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
b = np.ones(1 << 23)                      # the next one: fresh pages, or the freed ones again
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_the_command_lines_malloc_reuses_freed_memory():
    def faults(mode):
        done = subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, check=True)
        kept, count = done.stdout.split()
        return kept, int(count)

    assert faults("default")[1] >= 32              # a fresh mmap: every page faults (32 even as 2 MiB pages)
    kept, count = faults("keep")
    assert kept == "True" and count < 8              # the freed pages again


HUGE = """
import sys
import numpy as np
from aobake.core.budget import small_pages
def huge_kib():
    with open("/proc/self/smaps_rollup") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("AnonHugePages:"))
switched = small_pages() if sys.argv[1] == "small" else None
before = huge_kib()
a = np.ones(1 << 24)                      # 128 MiB, touched
print(switched, huge_kib() - before)
"""


def _transparent_huge_pages() -> str:
    try:
        with open("/sys/kernel/mm/transparent_hugepage/enabled") as fh:
            return fh.read()
    except OSError:
        return ""


@pytest.mark.skipif("[madvise]" not in _transparent_huge_pages(), reason="huge pages only where numpy asks")
def test_the_command_lines_arrays_take_small_pages():
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}

    def huge(mode):
        done = subprocess.run([sys.executable, "-c", HUGE, mode], capture_output=True, text=True, check=True,
                              env=env)
        switched, kib = done.stdout.split()
        return switched, int(kib)

    if huge("default")[1] == 0:
        pytest.skip("the kernel had no huge page to give numpy's array")
    assert huge("small") == ("True", 0)           # no huge page under the array
    env["NUMPY_MADVISE_HUGEPAGE"] = "1"            # the user's own choice stands
    switched, kib = huge("small")
    assert switched == "False" and kib > 0


THREADS = """
import threading
import numpy as np
from aobake.core.jit import SMALL
from aobake.io.scene import _cross_kernel
from aobake.sampling.texels import nearest_covered
rng = np.random.default_rng(5)
v, f = rng.normal(size=(300, 3)), rng.integers(0, 300, size=(5000, 3))
mask = rng.random((64, 64)) < 0.05
results, errors = {}, []
def cross(i):
    try:
        out = np.empty((len(f), 3)); _cross_kernel(v, f, out); results[i] = out
    except Exception as exc:
        errors.append(repr(exc))
def nearest(i):
    try:
        results[i] = nearest_covered(mask)[0]
    except Exception as exc:
        errors.append(repr(exc))
threads = [threading.Thread(target=cross if i % 2 else nearest, args=(i,)) for i in range(6)]
[t.start() for t in threads]; [t.join() for t in threads]
a = v[f[:, 0]]
ok = all(np.array_equal(results[i], np.cross(v[f[:, 1]] - a, v[f[:, 2]] - a)) for i in (1, 3, 5))
ok = ok and all(np.array_equal(results[i], results[0]) for i in (2, 4))
print(ok, errors)
"""


def test_kernels_first_called_from_several_threads_at_once():
    done = subprocess.run([sys.executable, "-c", THREADS], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "True []", done.stdout + done.stderr


def test_numpy_sign_interpolation_equals_the_kernels():
    from aobake.fields import signs

    rng = np.random.default_rng(5)
    ijk = np.unique(rng.integers(0, 40, size=(6000, 3)), axis=0).astype(np.int64)
    free = rng.random(len(ijk)) < 0.6
    free &= (ijk & 1).astype(bool).any(axis=1)  # (as grid_signs: only nodes with an odd index interpolate)
    span = (ijk.max(axis=0) + 2).astype(np.int64)
    marks = [np.zeros(int(np.prod(span)), np.bool_) for _ in range(2)]
    signs._mark_sign_nodes(ijk, free, span, marks[0])
    signs._mark_sign_nodes_numpy(ijk, free, span, marks[1])
    assert np.array_equal(*marks) and 0 < marks[0].sum() < marks[0].size
    needed = np.flatnonzero(marks[0])
    slot = np.full(marks[0].size, -1, np.int32)
    slot[needed] = np.arange(len(needed), dtype=np.int32)
    computed = rng.uniform(-0.2, 1.2, len(needed))
    out = [(np.empty(len(ijk)), np.empty(len(ijk), np.bool_)) for _ in range(2)]
    signs._interpolate_winding(ijk, free, span, slot, computed, 0.3, *out[0])
    signs._interpolate_winding_numpy(ijk, free, span, slot, computed, 0.3, *out[1])
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])  # bit for bit
    assert 0 < out[0][1].sum() < len(ijk)


@pytest.mark.parametrize("dense_lookup", [True, False])
def test_numpy_grid_reads_and_calcao_equal_the_kernels(dense_lookup):
    from dataclasses import replace

    from aobake.estimators import calcao
    from aobake.fields.exact import ExactSdf
    from aobake.fields.grid import _trilinear, _trilinear_numpy, sample_grid
    from aobake.io.load import load_scene
    from aobake.sampling.vertices import vertex_samples

    scene = load_scene(asset("spot/spot_triangulated.obj"))
    exact = ExactSdf(scene.vertices, scene.faces)
    normals = vertex_samples(scene).normals
    radius = 0.1
    grid = sample_grid(exact, scene.vertices, normals, radius)
    if not dense_lookup:
        grid = replace(grid, lookup=None)  # (cells found by binary search)
    rng = np.random.default_rng(6)
    taps = scene.vertices[rng.integers(0, len(scene.vertices), 20000)] + rng.normal(0, 0.05, (20000, 3))
    local = np.ascontiguousarray((taps - grid.center - grid.origin) / grid.cell)
    local[:5, 0] = [np.nan, -1e9, 1e9, -0.5, 0.0]  # (off the grid, and on its lowest plane)
    lookup = grid.lookup if grid.lookup is not None else np.zeros(0, np.int32)
    out = [np.empty(len(local)) for _ in range(2)]
    shape = np.asarray(grid.shape, np.int64)
    _trilinear(local, shape, grid.cells, lookup, grid.corners, grid.values, out[0])
    _trilinear_numpy(local, shape, grid.cells, lookup, grid.corners, grid.values, out[1])
    assert np.array_equal(out[0], out[1], equal_nan=True) and 0 < np.isnan(out[0]).sum() < len(local)
    fused = calcao.calc_ao(grid, scene.vertices, normals, radius, march=calcao._march)  # the kernel's pass
    with as_before_numba():
        loop = calcao.calc_ao(grid, scene.vertices, normals, radius)  # (few taps: numpy's loop)
    assert np.array_equal(fused.ao, loop.ao) and fused.evaluations == loop.evaluations
    assert fused.ao.min() < 0.9
