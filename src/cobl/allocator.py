"""The C allocator told to keep freed memory for reuse, for the programs that cobl runs.

A replan allocates and frees the same few MB many times (the refinement's ``[samples, people,
T]`` distances are 1.6 MB each). glibc's ``malloc`` hands blocks that large to ``mmap`` and
returns freed memory at the top of its heap to the system, so every one of them is paged in
afresh: in the closed loop at a 10 Hz replan the refinement's distances took 4.5 ms a call
against 0.9 ms with these settings (``cobl simulate --scene circle --humans orca --people 10
--robot unicycle --planners cobl-select --replan-every 1``, 2026-12-25). The cure is the
one PyTorch's CPU performance guide gives (an allocator that keeps memory), done in glibc's
own terms with ``mallopt``: blocks up to :data:`MMAP_THRESHOLD` come from the heap and up to
:data:`TRIM_THRESHOLD` of free memory stays in it. Plans are unchanged.

The command line (:func:`cobl.cli.main`, which also runs the ROS 2 node) calls
:func:`keep_freed_memory` once; a library should not change its host's allocator, so importing
cobl does not, and a program that embeds cobl may call it itself.
"""

from __future__ import annotations

import ctypes
import sys

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20  # bytes: glibc's largest (HEAP_MAX / 2 on 64-bit)
TRIM_THRESHOLD = 256 * 2**20  # bytes of free memory the heap keeps instead of returning


def keep_freed_memory() -> bool:
    """Tell glibc's allocator to serve blocks up to :data:`MMAP_THRESHOLD` from its heap and to
    keep up to :data:`TRIM_THRESHOLD` of freed memory (module docstring); process-wide, for
    good. True where it took both settings, False elsewhere (not Linux, or a C library
    without ``mallopt``, such as musl's that ignores it)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
