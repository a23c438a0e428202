"""Where the emit stage's independent jobs run: in process, or on a local process pool.

A job is `fn(show, job)` with a module-level `fn` and a picklable `job` (a part of the fleet or
of the log's ticks) and depends on nothing else, so every runner writes the same bytes; only
the wall time differs. The show goes to each worker once, when it starts. Results come back
in the order of the jobs, with at most a few jobs in flight per worker, so memory stays
bounded however many jobs there are.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from showc.errors import OutputError
from showc.parallel import default_workers, quiet_worker, stop_pool
from showc.show.model import Show

J = TypeVar("J")
R = TypeVar("R")

# Below this many trajectory values a pool costs more than it saves: starting and stopping
# two workers took 15-45 ms, and the drone files cost about 2 us per value in process (the
# bundled 64-drone show, 211,392 values: 0.36 s).
POOL_FROM_VALUES = 200_000
JOBS_IN_FLIGHT_PER_WORKER = 2

_worker_show: Show | None = None  # set in each worker process by `_start_worker`


def _start_worker(show: Show) -> None:
    global _worker_show
    quiet_worker()
    _worker_show = show


def _run(fn: Callable[[Show, Any], Any], job: Any) -> Any:
    assert _worker_show is not None, "a pool job ran in a process the pool did not start"
    return fn(_worker_show, job)


class EmitPool:
    """Runs emit jobs for one show; `workers` processes (None: all cores, 1: in process)."""

    def __init__(
        self, show: Show, workers: int | None = None, min_pool_values: int | None = None
    ) -> None:
        self.show = show
        self.workers = workers or default_workers()
        self.min_pool_values = POOL_FROM_VALUES if min_pool_values is None else min_pool_values
        self._executor: ProcessPoolExecutor | None = None

    def __enter__(self) -> EmitPool:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.close(finish=exc_type is None)

    def close(self, finish: bool = True) -> None:
        """Wait for the running jobs (they may be writing files) and drop the queued ones;
        finish=False (an error or a signal): stop the workers at once."""
        if self._executor is not None:
            stop_pool(self._executor, finish=finish)
            self._executor = None

    def processes(self, values: int) -> int:
        """How many processes a stage of `values` trajectory values runs on (1: in process)."""
        return 1 if self.workers <= 1 or values < self.min_pool_values else self.workers

    def map(self, fn: Callable[[Show, J], R], jobs: Iterable[J], values: int) -> Iterator[R]:
        """fn(show, job) for every job, results in job order; `values` sizes the stage."""
        if self.processes(values) == 1:
            for job in jobs:
                yield fn(self.show, job)
            return
        if self._executor is None:
            self._executor = ProcessPoolExecutor(
                max_workers=self.workers, initializer=_start_worker, initargs=(self.show,)
            )
        pending: deque[Future[R]] = deque()
        for job in jobs:
            pending.append(self._executor.submit(_run, fn, job))
            if len(pending) >= JOBS_IN_FLIGHT_PER_WORKER * self.workers:
                yield _result(pending.popleft())
        while pending:
            yield _result(pending.popleft())


def _result(future: Future[R]) -> R:
    try:
        return future.result()
    except BrokenProcessPool as exc:  # a worker was killed (out of memory, a signal)
        raise OutputError(
            f"a process writing the output stopped: {exc}", hint="try fewer --workers"
        ) from exc


def chunk_bounds(count: int, processes: int, most: int) -> list[tuple[int, int]]:
    """[start, stop) ranges over `count` items: about four per process (so that they even out
    the processes' loads), at most `most` items each (so that a job's data stays small)."""
    if count <= 0:
        return []
    size = max(1, min(most, -(-count // (4 * processes)) if processes > 1 else most))
    return [(start, min(start + size, count)) for start in range(0, count, size)]
