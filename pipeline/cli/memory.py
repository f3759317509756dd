"""Process-level memory-allocator settings for the pipeline's entry points.

A run allocates and frees arrays of a few hundred kilobytes to a few megabytes many
times over (states, quadratic forms, sub-step values). glibc's ``malloc`` hands memory
freed at the top of its heap back to the operating system once more than
``M_TRIM_THRESHOLD`` (128 KiB by default, adjusted upwards only slowly) is free, so the
next run touches fresh pages and pays a page fault for each: about 2.5 ms of a 10 ms BPE
run measured on the benchmark machine. :func:`configure_allocator` keeps up to
:data:`TRIM_THRESHOLD_BYTES` of freed memory for reuse and grows the heap in steps of
:data:`TOP_PAD_BYTES`.

Setting any of these turns off glibc's sliding mmap threshold, which otherwise rises
(to 32 MiB) as mmapped blocks are freed. Frozen at its 128 KiB start, every array of a
few megabytes would be a fresh ``mmap`` and a page fault per 4 KiB page each time it is
allocated (a 2.3 MB product: 0.75 ms instead of 0.22 ms). So the threshold is set to
:data:`MMAP_THRESHOLD_BYTES`, the sliding threshold's ceiling; larger arrays (long runs)
are still mapped and returned at once.

This is the entry points' business (``python -m pipeline``, Hydra jobs, the benchmarks),
never done at import: a program that embeds the library keeps its own settings.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys



log = logging.getLogger(__name__)


#: Freed memory kept at the top of the heap before any is returned [bytes].
TRIM_THRESHOLD_BYTES = 128 * 2**20


#: Extra memory obtained whenever the heap grows [bytes].
TOP_PAD_BYTES = 16 * 2**20


#: Blocks at least this large are mapped on their own and unmapped when freed [bytes].
MMAP_THRESHOLD_BYTES = 32 * 2**20


# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1


_M_TOP_PAD = -2


_M_MMAP_THRESHOLD = -3


_configured = False


def configure_allocator() -> bool:
    """Apply the settings above once per process (glibc on Linux only).

    Returns
    -------
    bool
        True when they are in effect (now or from an earlier call), False where the C
        library is not glibc or refuses them.
    """
    global _configured
    if _configured:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = all(bool(mallopt(option, value)) for option, value in (
        (_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
        (_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
        (_M_TOP_PAD, TOP_PAD_BYTES),
    ))
    if not ok:
        log.debug("mallopt refused the allocator settings; glibc defaults stay")
    _configured = ok
    return ok
