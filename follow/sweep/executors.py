"""Where units run: a local process pool (default) or a Dask cluster. Both yield ``(task, result | exception)`` as
units finish, in completion order; the caller orders the rows.

Failure policy, the same on both: a unit that raises is a failed row carrying its error (never retried: the replay is
deterministic, it would raise again); a unit whose worker process dies is resubmitted, a bounded number of times.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from types import TracebackType
from typing import Any, Protocol, TypeVar

from follow.sweep.spec import SweepError, missing_extra

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")
DEFAULT_MAX_ATTEMPTS = 3


class WorkerLostError(Exception):
    """A unit's worker process died (killed, out of memory, segfault) on every attempt."""


class Executor(Protocol):
    """Runs ``fn`` over tasks; yields each task with its result or the exception it raised, as they finish."""

    name: str
    workers: int

    def run(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[T, R | BaseException]]: ...

    def close(self) -> None: ...


class _Closing:
    def close(self) -> None:
        """Release the workers."""

    def __enter__(self) -> Any:
        return self

    def __exit__(self, tp: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class LocalPool(_Closing):
    """A process pool on this machine (spawn start method: workers import ``follow`` fresh, no forked state).

    Args:
        jobs: worker processes (default: the CPU count).
        max_attempts: how many times a unit is submitted when its pool breaks (a worker died) before it fails.
    """

    def __init__(self, jobs: int | None = None, max_attempts: int = DEFAULT_MAX_ATTEMPTS) -> None:
        self.workers = max(1, jobs or os.cpu_count() or 1)
        self.max_attempts = max_attempts
        self.name = f"local process pool ({self.workers} workers)"
        self.pool_starts = 0
        self._pool: ProcessPoolExecutor | None = None

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self.pool_starts += 1
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def run(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[T, R | BaseException]]:
        """Run ``fn`` over ``tasks``; rebuild the pool and resubmit unfinished units when a worker dies.

        The pool is kept between calls (workers import ``follow`` once) until :meth:`close`."""
        attempts = [0] * len(tasks)
        pending = list(range(len(tasks)))
        while pending:
            pool = self._get_pool()
            futures: dict[Future[R], int] = {}
            for i in pending:
                attempts[i] += 1
                futures[pool.submit(fn, tasks[i])] = i
            pending = []
            broken = False
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    broken = True
                    if attempts[i] >= self.max_attempts:
                        yield tasks[i], WorkerLostError(f"a worker process died on each of {attempts[i]} attempts")
                    else:
                        pending.append(i)
                    continue
                except Exception as exc:
                    yield tasks[i], exc
                    continue
                yield tasks[i], result
            if broken:
                self.close()
            if pending:
                log.warning("a worker process died: resubmitting %d unfinished unit(s) to a new pool", len(pending))
                pending.sort()

    def close(self) -> None:
        """Shut the pool down."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _follow_version() -> str:
    from follow import __version__

    return __version__


class DaskCluster(_Closing):
    """A running Dask cluster (``dask scheduler`` + ``dask worker`` processes) at ``address``.

    Tasks are submitted with no retries on exceptions; a unit whose worker dies is rescheduled by the scheduler until
    its ``distributed.scheduler.allowed-failures`` (default 3) is reached, then it fails with ``KilledWorker``.
    Every worker must import the same ``follow`` and see the recordings at the same paths.
    """

    def __init__(self, address: str, timeout_s: float = 30.0) -> None:
        try:
            self._distributed: Any = importlib.import_module("distributed")
        except ImportError:
            raise missing_extra("--scheduler (a Dask cluster)") from None
        try:
            self.client: Any = self._distributed.Client(address, timeout=timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {address}: {exc}",
                             "start one with `dask scheduler` (see docs/sweeps.md) or check --scheduler") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout_s)
            versions = self.client.run(_follow_version)
        except Exception as exc:
            self.client.close()
            raise SweepError(f"the Dask workers at {address} cannot run follow ({type(exc).__name__}: {exc})",
                             "install this follow on every worker (pip install -e .) or start them with PYTHONPATH "
                             "set to the repository") from None
        mine = _follow_version()
        wrong = {w: v for w, v in versions.items() if v != mine}
        if wrong:
            self.client.close()
            raise SweepError(f"Dask workers run follow {sorted(set(wrong.values()))}, this driver {mine}",
                             "install the same follow on every worker")
        self.workers = len(versions)
        self.name = f"Dask cluster {address} ({self.workers} workers)"

    def run(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[T, R | BaseException]]:
        """Submit every task; yield them as they finish (an exception, ``KilledWorker`` included, as the result)."""
        token = uuid.uuid4().hex[:8]
        futures = {self.client.submit(fn, t, key=f"follow-unit-{token}-{i}", pure=False, retries=0): t
                   for i, t in enumerate(tasks)}
        for fut in self._distributed.as_completed(list(futures)):
            task = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:
                yield task, exc
            else:
                yield task, result
            fut.release()

    def close(self) -> None:
        """Disconnect from the scheduler (the cluster keeps running)."""
        self.client.close()


def open_executor(jobs: int | None = None, scheduler: str | None = None) -> LocalPool | DaskCluster:
    """The local pool, or the Dask cluster at ``scheduler`` (``tcp://HOST:PORT``)."""
    if scheduler:
        return DaskCluster(scheduler)
    return LocalPool(jobs)
