"""Work split over the cores this process may use: one thread pool shared by the compiled kernels
that release the GIL (the world's channel, multitrack's passes), and the default of the commands'
``--jobs``.

The cores counted are those the process may run on (its CPU affinity: ``taskset``, a container's
cpuset), not the machine's, at most :data:`MAX`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from functools import cache

MAX = 4  # beyond this the kernels' work per call is too small to share


def cores(cap: int = MAX) -> int:
    """The cores this process may run on, between 1 and ``cap``."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # no affinity on this platform
        n = os.cpu_count() or 1
    return max(1, min(n, cap))


THREADS = cores()


@cache
def pool() -> ThreadPoolExecutor:
    """The shared pool, :data:`THREADS` workers (created on first use)."""
    return ThreadPoolExecutor(max_workers=THREADS, thread_name_prefix="rfcompass")


def each(fn: Callable, items: Iterable) -> list:
    """``[fn(x) for x in items]`` in order, over the shared pool when :data:`THREADS` > 1 and there is
    more than one item; the first exception raised is raised here. ``fn`` must not wait on the pool."""
    items = list(items)
    if THREADS > 1 and len(items) > 1:
        return list(pool().map(fn, items))
    return [fn(x) for x in items]
