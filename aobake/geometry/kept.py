"""The one object built last from a mesh's arrays, handed out again for arrays of the same contents.

A high-to-low bake reads the high-poly mesh several times (the projection's rays and closest points, the
field's band, the hidden samples' rays); each builder keeps the last structure it built here (``Kept``),
keyed by a digest of the arrays' bytes, so the same mesh is built into each structure once.  Only the last
one is kept, and it is dropped before the next build: a batch never holds one file's structures beside the
next one's.
"""

from __future__ import annotations

import hashlib
import threading
from typing import Callable

import numpy as np


class Kept:
    """The last object ``get`` built, by the digest of the arrays it was built from."""

    def __init__(self):
        self._key = None
        self._value = None
        self._lock = threading.Lock()

    def get(self, arrays: tuple[np.ndarray, ...], build: Callable[[], object]):
        """The object built last from ``arrays`` (contents compared), else ``build()``'s, kept."""
        digest = hashlib.blake2b(digest_size=16)
        for a in arrays:
            digest.update(np.ascontiguousarray(a).tobytes())
        key = tuple((a.shape, a.dtype.str) for a in arrays) + (digest.hexdigest(),)
        with self._lock:
            if key == self._key:
                return self._value
            self._key = self._value = None
        built = build()
        with self._lock:
            self._key, self._value = key, built
        return built

    def clear(self) -> None:
        """Drop what is kept (a benchmark timing a fresh build)."""
        with self._lock:
            self._key = self._value = None
