"""Give the memory of a dropped robot back to the system.

A Scene of another robot (its pinocchio models, coal meshes, the drawn meshes) is freed
when it is replaced, but glibc's allocator keeps the freed pages of its many small
allocations in its arenas, so a process that loads Baxter and the Nextage in turn grew by
~100 MB a switch (216 -> 578 MB over six loads) with nothing alive to show for it.
`release_freed_memory` collects the cycles that still hold the old models and returns the
free pages (`malloc_trim`); elsewhere than glibc it only collects.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc


@functools.cache
def _malloc_trim():
    """glibc's malloc_trim, or None where there is none (another libc, another system)."""
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def release_freed_memory() -> None:
    """Collect garbage and hand the allocator's free pages back (after a robot is dropped)."""
    gc.collect()
    trim = _malloc_trim()
    if trim is not None:
        trim(0)
