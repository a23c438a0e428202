"""Where the planner's independent work items run: in process, on a local process pool,
or on a Dask distributed cluster.

Each cluster job is a pure function of its inputs (see `showc.plan.show_plan.run_cluster_job`),
so every runner gives identical trajectories; only the wall time differs.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from showc.errors import ShowcError
from showc.plan.show_plan import ClusterJob, ClusterOutcome, MapFn, serial_map

# Below this much work a pool costs more in start-up and pickling than it saves (measured:
# the paper's four two-drone clusters, 400 drone-steps, take ~20 ms in process and ~150 ms
# through a pool; scale_1000's 23 clusters of carpet -> globe, ~4,600 drone-steps, 4.5 s in
# process and 2.8 s on two workers).
POOL_FROM_DRONE_STEPS = 2_000


def _work(jobs: list[ClusterJob]) -> int:
    return sum(len(job.cluster.drones) * job.cluster.steps for job in jobs)


def quiet_worker() -> None:
    """Start of every worker process: the parent alone handles Ctrl-C (and stops the workers);
    SIGTERM ends a worker at once; on Linux a worker also ends when its parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover
            pass


def stop_pool(pool: ProcessPoolExecutor, *, finish: bool) -> None:
    """Shut a pool down. finish: let the running jobs end (they may be writing files); else
    (an error, a signal) terminate the workers now, so that none outlives this process."""
    if finish:
        pool.shutdown(wait=True, cancel_futures=True)
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())
    # A signal can land while the pool is spawning a worker: started, not yet in the pool's
    # table, so the pool would never stop it, and it dies on a traceback when this process's
    # semaphores are gone (seen: SemLock._rebuild, FileNotFoundError). Our other children
    # are workers too (compile starts no other multiprocessing process).
    processes += [p for p in multiprocessing.active_children() if p not in processes]
    call_queue = getattr(pool, "_call_queue", None)
    if call_queue is not None:
        # Its feeder thread may be stuck writing jobs to the dead workers; do not wait for
        # it, here or at exit (CPython gh-107219, fixed on Windows only).
        call_queue.cancel_join_thread()
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=5.0)
        if process.is_alive():  # pragma: no cover
            process.kill()
            process.join()
    # The pool's manager thread sees its workers gone, fails the queued jobs and ends; joined
    # here, not at exit. (Cancelling them too would race it: CPython 3.11 sets their
    # exception without checking.)
    pool.shutdown(wait=True)


def default_workers() -> int:
    return (
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    )


@contextmanager
def cluster_runner(
    workers: int | None = None,
    scheduler: str | None = None,
    min_pool_work: int = POOL_FROM_DRONE_STEPS,
) -> Iterator[MapFn]:
    """A map function for the planner. `scheduler` (tcp://host:8786) selects Dask; rounds with
    less than `min_pool_work` drone-steps run in process."""
    if scheduler is not None:
        with _dask_map(scheduler) as map_fn:
            yield map_fn
        return
    count = workers or default_workers()
    if count <= 1:
        yield serial_map
        return
    pool: ProcessPoolExecutor | None = None

    def pooled(
        fn: Callable[[ClusterJob], ClusterOutcome], jobs: list[ClusterJob]
    ) -> Iterator[ClusterOutcome]:
        nonlocal pool
        if len(jobs) < 2 or _work(jobs) < min_pool_work:
            yield from serial_map(fn, jobs)
            return
        if pool is None:
            # Workers are started fresh (forkserver), never forked from this process: its QP
            # solver may have run multi-threaded (Clarabel's faer), and a fork inherits that
            # thread pool's locks without its threads, so a forked worker's first large QP
            # hung forever (measured: the test suite stalled in a pooled compile).
            pool = ProcessPoolExecutor(
                max_workers=count,
                mp_context=multiprocessing.get_context("forkserver"),
                initializer=quiet_worker,
            )
        # Largest first, so that one big cluster does not start last and hold up the round.
        ordered = sorted(jobs, key=lambda job: -_work([job]))
        # Not pool.map: its generator cancels the queued jobs when it is closed (an error or a
        # signal), which races the pool's own clean-up when `stop_pool` stops the workers.
        futures = [pool.submit(fn, job) for job in ordered]
        for future in futures:
            yield future.result()

    finished = False
    try:
        yield pooled
        finished = True
    finally:
        if pool is not None:
            stop_pool(pool, finish=finished)


@contextmanager
def _dask_map(scheduler: str) -> Iterator[MapFn]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # an optional extra
        raise ShowcError("--scheduler needs Dask: pip install 'showc[distributed]'") from exc
    try:
        client: Any = Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise ShowcError(
            f"cannot reach the Dask scheduler at {scheduler}: {exc}",
            hint="start one with 'dask scheduler' and workers with 'dask worker ADDRESS'",
        ) from exc

    def dask_map(
        fn: Callable[[ClusterJob], ClusterOutcome], jobs: list[ClusterJob]
    ) -> Iterator[ClusterOutcome]:
        if not jobs:
            return
        for future in as_completed(client.map(fn, jobs, pure=False)):
            yield future.result()

    try:
        yield dask_map
    finally:
        client.close()
