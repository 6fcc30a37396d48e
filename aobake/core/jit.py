"""numba's ``njit``, applied when a kernel is first called.

Importing numba costs about 0.4 s, and its first call (loading a kernel from the cache) another 0.6 s:
more than the rest of a small vertex bake, which calls no kernel at all (its kernels have numpy paths, which
``use_kernel`` picks under ``SMALL`` rows until numba has started).  A module writes
``from aobake.core.jit import njit, prange`` and decorates its kernels as it would with numba's; the decorator only
records the options.  On a kernel's first call numba is imported and, in the kernel's module, ``prange``
becomes numba's and every deferred kernel a numba dispatcher (so kernels that call kernels compile as
one), then the kernel compiles, from numba's on-disk cache after the first run.
"""

from __future__ import annotations

import functools
import threading

# Rows under which a kernel with a numpy path takes it, until numba has started (``use_kernel``).  Measured
# on ogre.obj's vertex bake (311k taps, 187k nodes; 2 cores): numba's start (its import and the cached
# kernels' load) costs about 1 s, the numpy paths 0.7 s more than the warm kernels; the slowest of them,
# calcAO's march, 0.55 us a tap more: 1M taps still cost less than the start.
SMALL = 1 << 20

_started = False  # numba imported and a kernel made (then every kernel is cheap to call)
prange = range    # outside a kernel; numba's prange inside one (set when the kernel compiles)
_LOCK = threading.RLock()  # a threaded scheduler's workers may call a kernel first at the same time


def started() -> bool:
    """Whether numba has been imported and a kernel made in this process (its threads may be running)."""
    return _started


class Deferred:
    """A kernel compiled by ``numba.njit(**options)`` on its first call."""

    def __init__(self, function, options: dict):
        self.py_func = function
        self.options = options
        self._dispatcher = None
        functools.update_wrapper(self, function)

    def dispatcher(self):
        """The numba dispatcher (imports numba on the first kernel's first use)."""
        if self._dispatcher is None:
            with _LOCK:
                if self._dispatcher is None:
                    _compile_module(self.py_func.__globals__)
        return self._dispatcher

    def __call__(self, *args):
        return self.dispatcher()(*args)


def _compile_module(names: dict) -> None:
    """Give every deferred kernel of the module whose globals are ``names`` its numba dispatcher, and put the
    dispatchers (of its own kernels and of those it imported) in its globals, where numba resolves calls."""
    global _started
    import numba

    _started = True
    if names.get("prange") is range:
        names["prange"] = numba.prange
    own = {name: value for name, value in names.items() if isinstance(value, Deferred)
           and value.py_func.__globals__ is names}
    made = {id(value): numba.njit(**value.options)(value.py_func) for value in own.values()}
    for name, value in list(names.items()):
        if isinstance(value, Deferred):
            names[name] = made[id(value)] if id(value) in made else value.dispatcher()  # another module's
    for value in own.values():  # published last: another thread sees a dispatcher only once names are set
        value._dispatcher = made[id(value)]


def use_kernel(rows: int) -> bool:
    """Whether a kernel with a numpy path should run compiled on ``rows`` rows: from ``SMALL`` on, or at
    any size once numba has started in this process (a batch's later files, a bake's later stages).  The
    two paths give the same results, bit for bit (tests/test_jit.py)."""
    return rows >= SMALL or _started


def njit(**options):
    """``numba.njit(**options)`` (always with ``cache=True``), deferred until the first call."""
    return lambda function: Deferred(function, {"cache": True, **options})


def row_bands(rows: int, stride: int, end: int | None = None):
    """Bounds of bands of whole rows for a kernel whose rows' increments would race (a scatter into an
    image): ``rows`` rows of ``stride`` flat indices each cut into as many bands as numba has threads, as
    flat indices from 0 to ``end`` (default rows * stride).  Each band reads every input row and writes
    only its own, so the kernel is parallel and its sums keep the serial order, bit for bit (twice as many
    bands, for balance, cost more in reading than they gained: benchmarks/components.py --bands)."""
    import numba
    import numpy as np

    count = max(1, min(rows, numba.get_num_threads()))
    bounds = np.unique(np.linspace(0, rows, count + 1).round().astype(np.int64)) * stride
    bounds[-1] = rows * stride if end is None else end
    return bounds
