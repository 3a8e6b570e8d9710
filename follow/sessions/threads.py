"""Helper threads for the compiled kernels that release the GIL (today the exact SOR search, ``perception.sor.threads``).

The pure core starts no threads: it takes a parallel map injected by the caller, as it takes its clock.
``thread_map(threads)`` is that map: it runs the calls at once, the calling thread doing the first, on a process-wide
pool of helper threads that grows to the largest count asked for.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

_POOL: tuple[ThreadPoolExecutor, int] | None = None  # the helper threads and how many
_POOL_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    """At least ``workers`` helper threads (a smaller pool is dropped: its threads end once no caller holds it)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL[1] < workers:
            _POOL = (ThreadPoolExecutor(max_workers=workers, thread_name_prefix="follow-kernel"), workers)
        return _POOL[0]


@dataclass(frozen=True)
class ThreadMap:
    """A :class:`follow.perception.knn.Parallel` over ``threads`` threads: this one runs the first call, helper
    threads the others."""

    threads: int

    def __call__(self, calls: Sequence[Callable[[], Any]]) -> list[Any]:
        if len(calls) <= 1:
            return [call() for call in calls]
        helpers = [_pool(self.threads - 1).submit(call) for call in calls[1:]]
        first = calls[0]()
        return [first, *(h.result() for h in helpers)]


def thread_map(threads: int) -> ThreadMap | None:
    """The parallel map for ``threads`` threads, or None for one (the pure core then runs on the calling thread)."""
    return ThreadMap(threads) if threads > 1 else None
