"""Memory estimates: refuse a bake that can't fit before allocating it, with a setting that fits.

The estimates count the large arrays of each stage (bytes per texel sample,
per tap, per node of the grid's dense index) with measured per-item costs;
a bake is refused when one stage would need more than ``SHARE`` of the memory
the system reports available.
"""

from __future__ import annotations

import os

from .errors import ResourceError

SHARE = 0.8
BYTES_PER_TEXEL_SAMPLE = 260   # raster hits, sample points/normals, weights, AO (measured ~230)
BYTES_PER_TEXEL = 64           # bincounts, coverage, the padding's distance transform and indices
BYTES_PER_TAP = 24             # a tap's cell key, and sorting it when the grid is too large for a dense index
BYTES_PER_DENSE_NODE = 10      # the dense index: two marks, node slot, cell lookup


def available_bytes() -> int:
    """Memory available to a new allocation: MemAvailable (Linux), else physical memory."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return 1 << 62


def require(needed: float, what: str, advice: str) -> None:
    """Raise ``ResourceError`` if ``needed`` bytes don't fit; ``advice`` names a setting that does."""
    have = available_bytes()
    if needed > SHARE * have:
        raise ResourceError(f"{what} needs about {needed / 2 ** 30:.1f} GiB, but {have / 2 ** 30:.1f} GiB is "
                            f"available: {advice}")


def fits_factor(needed: float) -> float:
    """How much smaller a quantity must get for ``needed`` bytes to fit (>= 1)."""
    return max(1.0, needed / (SHARE * available_bytes()))
