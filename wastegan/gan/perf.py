"""CPU allocator setting for large activation tensors (a speed detail, not part of the method).

glibc's malloc serves blocks above its mmap threshold (at most 32 MB by default) with fresh ``mmap``
pages and returns them with ``munmap`` when freed. A GenXL forward pass at 256^2 allocates tens of
activation tensors of that size per batch, so each one page-faults its memory in again: element-wise
passes then run ~3x slower than on reused memory. Raising the mmap threshold (and the trim threshold)
keeps freed blocks in the heap for reuse. The process keeps its peak memory instead of returning it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_applied = False


def reuse_freed_memory(threshold_bytes: int = 1 << 30) -> bool:
    """Ask glibc to keep blocks up to ``threshold_bytes`` in the heap; True when applied (Linux/glibc)."""
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False  # not glibc (e.g. musl): leave the allocator alone
    ok = mallopt(_M_MMAP_THRESHOLD, threshold_bytes) == 1 and mallopt(_M_TRIM_THRESHOLD, 2 * threshold_bytes) == 1
    _applied = bool(ok)
    return _applied
