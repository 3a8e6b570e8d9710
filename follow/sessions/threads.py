"""Helper threads for the compiled kernels that release the GIL (today the exact SOR search, ``perception.sor.threads``).

The pure core starts no threads: it takes a parallel map injected by the caller, as it takes its clock.
``thread_map(workers)`` is that map: it runs the calls at once, the calling thread doing the first, on a process-wide
pool of helper threads that grows to the largest count asked for.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from follow.perception.knn import Parallel

_POOL: tuple[ThreadPoolExecutor, int] | None = None  # the helper threads and how many
_POOL_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    """At least ``workers`` helper threads (a smaller pool is dropped: its threads end once no caller holds it)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL[1] < workers:
            _POOL = (ThreadPoolExecutor(max_workers=workers, thread_name_prefix="follow-kernel"), workers)
        return _POOL[0]


def thread_map(threads: int) -> Parallel | None:
    """A parallel map over ``threads`` threads (this one and ``threads − 1`` helpers), or None for one thread."""
    if threads <= 1:
        return None

    def run(calls: Sequence[Callable[[], Any]]) -> list[Any]:
        if len(calls) <= 1:
            return [call() for call in calls]
        helpers = [_pool(threads - 1).submit(call) for call in calls[1:]]
        first = calls[0]()
        return [first, *(h.result() for h in helpers)]

    return run
