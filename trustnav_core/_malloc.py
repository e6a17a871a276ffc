"""Keep freed tensor memory in the process instead of handing it back to the OS (glibc only).

CPU torch allocates every tensor with ``malloc``. glibc serves a block above its *mmap threshold*
with a fresh ``mmap`` and gives memory above its *trim threshold* back to the OS when it is freed,
so the next forward page-faults the same pages back in, zero-filled by the kernel. A policy forward
at batch 32 makes and frees maps of 0.1–0.7 MB in every layer (the moment forward twice as many as
the deterministic one), and paid that again in every call: ``bench moments`` measured the
deterministic forward at batch 32 about a third faster with the thresholds below (1.8 against
2.8 ms, same machine, same minutes), and the moment forward's ratio to it 2.28 against 2.46.
Results are bit for bit the same; the process keeps up to ``TRIM_THRESHOLD_BYTES`` of freed memory.

A user who set glibc's own ``MALLOC_*_`` variables keeps them: we change nothing then.
"""

from __future__ import annotations

import ctypes
import os
import sys

M_TRIM_THRESHOLD = -1  # glibc <malloc.h> parameter numbers
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 * 2**20  # glibc's largest allowed value on 64-bit systems
TRIM_THRESHOLD_BYTES = 64 * 2**20


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds (module docstring); True if both were set."""
    if not sys.platform.startswith("linux") or any(k.startswith("MALLOC_") for k in os.environ):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # absent outside glibc (musl, …)
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
