"""How many OpenMP threads a compiled batch may run: the CPUs available by default, at most :data:`MAX_THREADS`.

libgomp neither refuses nor survives an absurd team size: ``threads=32768``
ends in its fatal error "Thread creation failed" and ``threads=100000`` in a
segmentation fault inside the runtime, both after the inputs were prepared.
Every back end (the CasADi batch, the SIMD kernel, the firmware loop) takes
its thread count through :func:`resolve_threads`, so the limit is one number
checked before any work.
"""

from __future__ import annotations

import os

import numpy as np

from aftc_sym import ParameterError

__all__ = ["MAX_THREADS", "available_cpus", "resolve_threads"]

#: Most threads one batch call runs. Far above the cores of any one machine (threads beyond the
#: cores only take turns), far below where thread creation fails (a few thousand, by the limits
#: of the process and the memory for the thread stacks).
MAX_THREADS = 1024


def available_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def resolve_threads(threads) -> int:
    """``threads`` checked (an integer in ``[1, MAX_THREADS]``), or the CPUs available when None.

    Examples
    --------
    >>> resolve_threads(4)
    4
    >>> resolve_threads(100000)
    Traceback (most recent call last):
    ...
    aftc_sym.core._errors.ParameterError: threads must be an integer in [1, 1024] (MAX_THREADS), got 100000
    """
    if threads is None:
        return min(available_cpus(), MAX_THREADS)
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= MAX_THREADS:
        raise ParameterError(f"threads must be an integer in [1, {MAX_THREADS}] (MAX_THREADS), got {threads!r}")
    return int(threads)
