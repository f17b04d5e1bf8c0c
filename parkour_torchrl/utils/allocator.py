"""glibc's malloc told to keep freed blocks for reuse, so that large tensors stop costing page faults.

Why: glibc serves every allocation above its mmap threshold (128 KiB at start, raised
to at most 32 MiB as such blocks are freed) with a fresh ``mmap`` and hands it back to
the kernel on ``free``. A CPU training iteration allocates the same large activations
every step (the student's first convolution writes 77 x 32 x 54 x 83 floats, 44 MB), so
each allocation is fresh memory whose first touch costs a page fault per 4 KiB page, more
than the arithmetic: that convolution's forward ran 6x faster with the threshold raised
(``docs/performance.md``). jemalloc or tcmalloc under
``LD_PRELOAD`` do the same, but need a package and a launcher; ``mallopt`` needs neither.
CUDA memory has its own caching allocator and is not touched.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["keep_freed_memory"]

# glibc's malloc.h
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_INT_MAX = 2**31 - 1


def keep_freed_memory(mmap_threshold: int = 1 << 30) -> bool:
    """Has glibc's ``malloc`` serve blocks below ``mmap_threshold`` bytes from its heap and keep them when freed.

    Call it once, early in a process (the recipes do). Freed blocks are then reused by
    the next allocation of the same size instead of going back to the kernel, so the
    process's resident memory stays near its peak rather than falling between
    iterations. A no-op elsewhere than Linux with glibc (macOS, musl).

    Args:
        mmap_threshold: blocks of at least this many bytes still get their own ``mmap``
            (and are returned on ``free``); at most ``2**31 - 1``.

    Returns:
        Whether glibc took both settings (False without glibc).

    Raises:
        ValueError: for a threshold outside ``1 .. 2**31 - 1``.

    Examples:
        >>> import sys
        >>> keep_freed_memory() == sys.platform.startswith("linux")  # glibc on this project's machines
        True
    """
    if isinstance(mmap_threshold, bool) or not isinstance(mmap_threshold, int) or not 1 <= mmap_threshold <= _INT_MAX:
        raise ValueError(f"mmap_threshold must be an int in 1 .. {_INT_MAX} (bytes), got {mmap_threshold!r}")
    libc = _glibc()
    if libc is None:
        return False
    # the top of the heap is not given back either (a trim would page-fault it in again)
    trim = libc.mallopt(_M_TRIM_THRESHOLD, _INT_MAX)
    mmap = libc.mallopt(_M_MMAP_THRESHOLD, mmap_threshold)
    return bool(trim) and bool(mmap)


def _glibc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # glibc only (musl has mallopt as a stub)
    except (OSError, AttributeError):
        return None
    return libc
