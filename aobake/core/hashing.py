"""splitmix64's finaliser on uint64 arrays: the hash of a ray's seed (estimators.raytrace, whose kernel has
its own, the same) and of a row of values (sampling.vertices.groups_of_equal_rows)."""

from __future__ import annotations

import numpy as np


def splitmix64(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser of uint64 ``z``, wrapping as the C original does."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))
