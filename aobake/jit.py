"""numba's ``njit``, applied when a kernel is first called.

Importing numba costs about 0.2 s, and its first call (loading a kernel from the cache) another 0.2 s:
more than the rest of a small vertex bake, which calls no kernel at all (its two, the face cross products
and the taps' cell keys, have numpy paths for inputs under ``SMALL``).  A module writes
``from .jit import njit, prange`` and decorates its kernels as it would with numba's; the decorator only
records the options.  On a kernel's first call numba is imported and, in the kernel's module, ``prange``
becomes numba's and every deferred kernel a numba dispatcher (so kernels that call kernels compile as
one), then the kernel compiles, from numba's on-disk cache after the first run.
"""

from __future__ import annotations

import functools

SMALL = 1 << 18   # rows under which a kernel with a numpy path takes it (numpy's cost < numba's 0.4 s start)

prange = range    # outside a kernel; numba's prange inside one (set when the kernel compiles)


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
            import numba

            names = self.py_func.__globals__
            if names.get("prange") is range:
                names["prange"] = numba.prange
            self._dispatcher = numba.njit(**self.options)(self.py_func)
            for name, value in list(names.items()):  # kernels this one calls: numba must see dispatchers
                if isinstance(value, Deferred):
                    names[name] = value.dispatcher()
        return self._dispatcher

    def __call__(self, *args):
        return self.dispatcher()(*args)


def njit(**options):
    """``numba.njit(**options)`` (always with ``cache=True``), deferred until the first call."""
    return lambda function: Deferred(function, {"cache": True, **options})


def loaded() -> bool:
    """Whether numba has been imported in this process (tests: a small vertex bake never imports it)."""
    import sys

    return "numba" in sys.modules
