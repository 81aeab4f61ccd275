"""A pair worker's memory: what it frees is kept for its next arrays, in small pages.

A 24 MP pair allocates many 96 MB temporaries. By default glibc maps each one freshly
(``mmap``) and unmaps it when freed, and numpy asks the kernel for transparent huge pages on
them, so every temporary is faulted in again; on a virtual machine first touching huge pages
is slow (1 GB in 4 to 6 s on the 2-core machine of ``docs/performance.md``, 0.45 s in 4 KB
pages, 0.05 s once the process owns it). With the heap never trimmed nor bypassed and small
pages, a worker faults its peak in once: the shoot's cold run took 1.7 s per pair instead of
3.8, at 0.92 GB peak RSS instead of 0.83. Dask workers are left alone: their memory manager
watches RSS, which a kept heap no longer lowers.
"""

from __future__ import annotations

import ctypes
import platform

import numpy as np

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
_M_MMAP_MAX = -4
_NEVER_TRIM = 2**31 - 1  # bytes free at the heap's top before it is given back (int's largest)
_KEPT: list[bool] = []


def keep_freed_memory() -> None:
    """Once per process, on glibc: large arrays from the heap (no ``mmap``), the heap never
    given back, no huge-page advice from numpy. Elsewhere nothing changes."""
    if _KEPT:
        return
    _KEPT.append(True)
    core = np._core if hasattr(np, "_core") else np.core  # numpy 2, numpy 1
    hugepage_advice = getattr(core.multiarray, "_set_madvise_hugepage", None)
    if hugepage_advice is not None:
        hugepage_advice(False)
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        libc = ctypes.CDLL(None)
        libc.mallopt(_M_MMAP_MAX, 0)
        libc.mallopt(_M_TRIM_THRESHOLD, _NEVER_TRIM)
