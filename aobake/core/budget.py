"""Memory estimates: refuse a bake that can't fit before allocating it, with a setting that fits.

The estimates count the large arrays of each stage (bytes per texel sample,
per tap, per node of the grid's dense index) with measured per-item costs;
a bake is refused when one stage would need more than ``SHARE`` of the memory
the system reports available.
"""

from __future__ import annotations

import os

from aobake.core.errors import ResourceError

SHARE = 0.8
BYTES_PER_TEXEL_SAMPLE = 260   # raster hits, sample points/normals, weights, AO (measured ~230)
BYTES_PER_TEXEL = 64           # bincounts, coverage, the padding's distance transform and indices
BYTES_PER_TAP = 24             # a tap's cell key, and sorting it when the grid is too large for a dense index
BYTES_PER_DENSE_NODE = 10      # the dense index: two marks, node slot, cell lookup
BYTES_PER_RAY_TRIANGLE = 200   # projection: Embree's scene of a high-poly triangle, its float32 and index copies
BYTES_PER_PROJECTED_SAMPLE = 160  # projection: rays, hits, barycentrics, points and normals on the high surface
DENSE_LIMIT = 1 << 27          # nodes of a grid's virtual dense box up to which its cells and signs are marked
                               # in dense arrays (beyond: sorted keys, node-by-node signs)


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


def keep_freed_memory() -> bool:
    """Have glibc's malloc keep freed memory for reuse instead of handing it back to the system: for the
    command line, whose process owns its heap (a library caller's process is never changed).

    By default every array of 32 MiB and more (a 2048^2 float64 image) is a fresh mmap, and freed memory
    at the heap's top goes back to the system, so each new large temporary page-faults on every page it
    touches.  With arrays under 1 GiB taken from the heap and kept there, the truck's 2048^2 bake went
    3.5 -> 3.15 s (whole process, median of 7); peaks: the 1.1M bunny unchanged, igea at 4096^2
    2.51 -> 2.64 GB.  False where the C library has no ``mallopt`` (not glibc).
    """
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    trim_threshold, top_pad, mmap_threshold = -1, -2, -3  # glibc's M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD
    settings = ((mmap_threshold, 1 << 30), (trim_threshold, 1 << 30), (top_pad, 256 << 20))
    return all(mallopt(key, value) == 1 for key, value in settings)


def small_pages() -> bool:
    """Stop numpy advising transparent huge pages for its large arrays: for the command line, as
    ``keep_freed_memory`` (a library caller's process is never changed), unless NUMPY_MADVISE_HUGEPAGE says.

    numpy asks the kernel for 2 MiB pages for every array of 4 MiB and more.  In a virtual machine whose
    host backs guest memory lazily (Firecracker here, with free page reporting), a huge page's first touch
    costs the host a fault per 2 MiB block it has reclaimed: a fresh 500 MiB array took 2.4-3.6 ms per MiB
    to touch with huge pages and 0.36-0.43 with 4 KiB ones (six interleaved processes each).  A texture
    bake touches most of its heap once (the truck's 2048^2: 620 MB), so this was most of its run-to-run
    spread: 3.44 -> 2.46 s (median of 5, interleaved).  False where numpy has no such switch or the
    variable is set.
    """
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    import numpy as np

    core = getattr(np, "_core", None) or np.core  # numpy 2's name, else numpy 1's
    switch = getattr(getattr(core, "multiarray", None), "_set_madvise_hugepage", None)
    if switch is None:
        return False
    switch(False)
    return True


def tune_command_line() -> None:
    """The command line's process settings: malloc keeps freed memory, numpy's arrays take small pages,
    and work may be started ahead in a forked child (``core.ahead``)."""
    from aobake.core import ahead

    keep_freed_memory()
    small_pages()
    ahead.allow()
