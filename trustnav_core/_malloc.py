"""Keep freed tensor memory in the process instead of handing it back to the OS (glibc only).

CPU torch allocates every tensor with ``malloc``. glibc serves a block above its *mmap threshold*
with a fresh ``mmap`` and gives memory above its *trim threshold* back to the OS when it is freed,
so the next forward page-faults the same pages back in, zero-filled by the kernel. A policy forward
at batch 32 makes and frees maps of 0.1–0.7 MB in every layer, and paid that again in every call:
on the book's 2-core AMD EPYC the deterministic forward at batch 32 took 2.2–2.4 ms with the
thresholds below against 3.3 ms without (two processes of each, alternated, same minutes), and the
moment forward gained about as much, so their ratio barely moved (2.24–2.28 against 2.17–2.23).
Results are bit for bit the same; the process keeps up to ``TRIM_THRESHOLD_BYTES`` of freed memory.
With glibc's dynamic thresholds, one call with huge buffers (the low-rank trunk at batch 32) also
changed the time of every call after it: the moment forward read 1.7× the deterministic one in
rounds beside it and 2.4× in rounds of its own; with these thresholds, 2.3× in both.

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
