"""Deferred kernels: a small vertex bake never starts numba, and the numpy paths it takes instead give the
kernels' results bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from aobake.core.jit import SMALL
from aobake.geometry.bounds import row_bounds
from aobake.io.scene import _cross_kernel
from aobake.fields.grid import _cells_of_taps, _mark_cells_of_taps, _tap_keys

from conftest import ROOT, asset


def test_a_small_vertex_bake_never_imports_numba(tmp_path):
    out = tmp_path / "spot.glb"
    code = ("import json, sys, aobake; "
            f"r = aobake.bake({str(asset('spot/spot_triangulated.obj'))!r}, {str(out)!r}); "
            "print(json.dumps([('numba' in sys.modules), r.counts['samples']]))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    numba_loaded, samples = json.loads(done.stdout.strip().splitlines()[-1])
    assert samples > 0 and out.exists()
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
    assert np.array_equal(_cells_of_taps(points, normals, heights, center, origin, cell, shape), keys)
    # marking the cells of the taps (the kernel's path: over SMALL taps) marks exactly these keys
    many = -(-SMALL // keys.size) + 1
    mark = np.zeros(int(np.prod(shape)), bool)
    _mark_cells_of_taps(np.tile(points, (many, 1)), np.tile(normals, (many, 1)), heights, center, origin, cell,
                        shape, mark)
    assert np.array_equal(np.flatnonzero(mark), np.unique(keys))


@pytest.mark.parametrize("odd", [None, np.nan, np.inf, -np.inf])
def test_row_bounds_equal_numpys_min_and_max(odd):
    rng = np.random.default_rng(11)
    for rows in (SMALL + 7, 1000):  # the kernel's path, and numpy's
        points = rng.normal(size=(rows, 3)) * [1.0, 1e6, 1e-6] + [0.0, -3e5, 7.0]
        if odd is not None:
            points[rows // 3, 1] = odd
        want = np.stack([points.min(axis=0), points.max(axis=0)])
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
