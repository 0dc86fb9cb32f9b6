"""Keep freed memory in the process for reuse: the CPU training step's largest cost that was not arithmetic.

A MAT step allocates and frees the same few dozen 7–10 MB activations (28 × 16 × 61 × 61 floats) in
each of its α + 1 passes. glibc's malloc serves blocks that large with mmap and unmaps them on free, so
every pass paid the kernel's page faults to zero fresh pages again: on this 2-core machine that was
~20 % of a MAT step (docs/training.md, "Speed on the CPU"). Raising the mmap threshold to its maximum
and never trimming the heap makes those blocks come from, and return to, the heap instead. Nothing
numerical changes; the cost is that the process keeps its peak memory until it exits.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

# mallopt parameters (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's upper limit on 64-bit systems
NEVER_TRIM = 2**31 - 1
TOP_PAD = 64 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Serve blocks up to 32 MB from the heap and never return freed heap memory to the OS.

    Returns True when glibc accepted every setting, False elsewhere (macOS, musl: nothing is changed).
    Process-wide and idempotent; call it before the work that allocates.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    settings = ((M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX), (M_TRIM_THRESHOLD, NEVER_TRIM), (M_TOP_PAD, TOP_PAD))
    return all(mallopt(param, value) == 1 for param, value in settings)
