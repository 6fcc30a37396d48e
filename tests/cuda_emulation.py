"""The CUDA kernels run on the CPU, one thread after another: ``aobake/backends/kernels.cu`` compiled by the
host's C++ compiler under a small header (the CUDA built-ins a sequential run needs), and a stand-in for
the few CuPy calls of ``aobake.backends.cuda_kernels`` (numpy arrays in host memory).  So the GPU tests run
where there is no GPU (CI): the kernels' arithmetic, their BVHs and the Python glue are checked against the
CPU path; what only a GPU shows (races between threads, memory limits, NVRTC itself) is not, nor is the
seams' stitch, which the GPU solves with cupyx (scipy's solve stands in).

A bottom-up pass (``refit``, ``moments``) stays valid run in sequence: the first child to arrive at a node
leaves, the second, later in the sequence, finds the first's result written.  The built-ins
(``blockIdx``...) are per host thread: ``fields.exact.ExactSdf`` builds its two trees in threads of their
own, and shared ones let one tree's kernels write into the other's (the GPU-signed bake of
stanford-bunny.obj differed from the CPU's by up to 1.0 at 15,000 vertices).
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import types
from pathlib import Path

import numpy as np

KERNELS = Path(__file__).resolve().parents[1] / "aobake" / "backends" / "kernels.cu"

HEADER = r"""
#include <math.h>
struct Dim { unsigned x; };
static thread_local Dim blockIdx, threadIdx, blockDim;  // (per host thread: the trees build in threads of their own)
#define __global__
#define __device__
static inline int atomicAdd(int* p, int v) { int o = *p; *p += v; return o; }
static inline void __threadfence() {}
template <class T> static inline T __ldcg(const T* p) { return *p; }
static inline int __clz(int x) { return x == 0 ? 32 : __builtin_clz((unsigned)x); }
static inline int __clzll(long long x) { return x == 0 ? 64 : __builtin_clzll((unsigned long long)x); }
"""


def unavailable() -> str | None:
    """Why the kernels can't be emulated here (no C++ compiler), or None."""
    return None if shutil.which("g++") else "no g++ to compile the CUDA kernels for the CPU"


def build(folder: Path) -> ctypes.CDLL:
    """kernels.cu compiled for the CPU, with ``run_NAME(threads, *args)`` for each kernel."""
    source = KERNELS.read_text().replace('extern "C" {', "", 1)
    source = source[:source.rstrip().rfind("}")]  # (the extern "C" block's closing brace)
    runners = []
    for name, params in re.findall(r"__global__ void (\w+)\(([^)]*)\)", source):
        params = " ".join(params.split())
        names = ", ".join(p.split()[-1].lstrip("*") for p in params.split(","))
        runners.append(f"void run_{name}(long long threads_, {params}) {{ blockDim.x = 1; threadIdx.x = 0; "
                       f"for (long long t_ = 0; t_ < threads_; t_++) {{ blockIdx.x = (unsigned)t_; {name}({names}); }} }}")
    code = folder / "kernels_cpu.cpp"
    code.write_text(HEADER + source + '\nextern "C" {\n' + "\n".join(runners) + "\n}\n")
    library = folder / "kernels_cpu.so"
    subprocess.run(["g++", "-O2", "-ffp-contract=off", "-shared", "-fPIC", "-o", str(library), str(code)],
                   check=True, capture_output=True, text=True)
    return ctypes.CDLL(str(library))


def _argument(value):
    if isinstance(value, np.ndarray):
        assert value.flags.c_contiguous, "a kernel was passed an array that is not contiguous"
        return ctypes.c_void_p(value.ctypes.data)
    kinds = {np.int32: ctypes.c_int, np.uint32: ctypes.c_uint, np.int64: ctypes.c_longlong, np.float32: ctypes.c_float,
             np.float64: ctypes.c_double}
    return kinds[type(value)](value.item())


def install(monkeypatch, library: ctypes.CDLL) -> None:
    """CuPy's stand-in in ``sys.modules`` and the kernels' launches sent to ``library``, for one test."""
    import sys

    from aobake.backends import cuda_kernels

    class OutOfMemoryError(MemoryError):
        pass

    cupy = types.ModuleType("cupy")
    for name in ("uint8", "uint64", "int32", "int64", "float32", "float64", "empty", "zeros", "ones", "full", "argsort"):
        setattr(cupy, name, getattr(np, name))
    cupy.asarray = lambda a, dtype=None: np.ascontiguousarray(np.asarray(a, dtype=dtype))
    cupy.array = lambda a, dtype=None: np.array(a, dtype=dtype)  # (a copy, as on the card)
    cupy.asnumpy = np.asarray
    cupy.__version__ = "emulated on the CPU"
    cupy.cuda = types.SimpleNamespace(
        runtime=types.SimpleNamespace(getDeviceCount=lambda: 1, memGetInfo=lambda: (0, 0)),
        memory=types.SimpleNamespace(OutOfMemoryError=OutOfMemoryError))
    monkeypatch.setitem(sys.modules, "cupy", cupy)

    def launch(name, count, *args):
        if count:
            getattr(library, "run_" + name)(ctypes.c_longlong(count), *[_argument(a) for a in args])
    monkeypatch.setattr(cuda_kernels, "_launch", launch)
    from aobake.backends.cuda import CudaBackend

    monkeypatch.setattr(CudaBackend, "seam_solve", None)  # (cupyx's sparse solver is no kernel of ours: scipy's)
