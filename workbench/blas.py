"""BLAS on one thread for the trajectory's small linear solves.

On two cores OpenBLAS's threads make the fit's solves of a few hundred unknowns 10x
slower (measured: a 300x300 Cholesky 115 ms with 2 threads, 1.2 ms with 1).
threadpoolctl's `threadpool_limits` scans the process's loaded libraries at every call
(5.7 ms the first time in a process, 1.3 ms later); its controller, made once, sets and
restores the limit in 0.02-0.06 ms, so that every build may enter the limit itself.
"""

from __future__ import annotations

import functools
from contextlib import AbstractContextManager

from threadpoolctl import ThreadpoolController


def one_blas_thread() -> AbstractContextManager:
    """A context in which BLAS runs on one thread (the previous limit restored after it;
    nesting is harmless)."""
    return _controller().limit(limits=1, user_api="blas")


@functools.cache
def _controller() -> ThreadpoolController:
    """The process's BLAS and OpenMP libraries, found once: they are loaded with NumPy,
    before any trajectory is built, and never change."""
    return ThreadpoolController()
