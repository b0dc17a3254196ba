"""Where the chunk passes run: in this process, or as dask.distributed tasks.

A pass is a list of independent tasks ``fn(*args)`` (one per group of chunks);
:meth:`Engine.run` returns their results in order and calls ``on_result`` as
each arrives, so a reduction (a Gram sum) holds one partial result at a time.
Tasks are pure functions of the store's path and small factor matrices, so a
task lost with its worker is simply run again by the scheduler.

Every task runs with BLAS held to one thread (:func:`one_blas_thread`), in this
process and inside every dask worker: a worker is one core. On a shared machine
OpenBLAS's own threads wait for each other after every call (measured 17x slower
on a Gram block at load 10), and a "1 worker" run that used both cores could not
be told apart from a 2-worker one in the time model (docs/SCALE.md).
"""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Any

import threadpoolctl
from threadpoolctl import threadpool_info, threadpool_limits

from .._extras import require
from ..progress import ProgressCallback, report

__all__ = ["DaskEngine", "Engine", "LocalEngine", "make_engine", "one_blas_thread"]

log = logging.getLogger(__name__)


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Hold BLAS to one thread in this process for the block (a pass of tasks).

    OpenBLAS's thread count (pthreads build, as in the numpy and scipy wheels) is
    process-wide, and threadpoolctl lets only one thread at a time change it: the
    limit is set here, in the thread that runs the pass, and covers the tasks on
    its worker threads; the previous count is restored at the end.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _blas_counts() -> set[int]:
    return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


def _hold_worker_blas_to_one_thread() -> None:
    """In a dask worker: set BLAS to one thread for this worker process, for good.

    The nanny's environment (``OPENBLAS_NUM_THREADS=1``) covers only workers it
    spawned with dask's default configuration; a worker started otherwise has one
    BLAS thread per core. A task thread cannot restore a count another task thread
    of the worker may rely on, so the setting stays. threadpoolctl ignores a thread
    that does not control OpenBLAS (another thread of the worker set it before):
    that control is released first, since in a worker only tasks call BLAS.
    """
    if _blas_counts() <= {1}:
        return
    threadpool_limits(limits=1, user_api="blas")
    if not _blas_counts() <= {1}:
        release = getattr(threadpoolctl.OpenBLASController, "clear_controlling_thread", None)
        if release is not None:
            release(force=True)
            threadpool_limits(limits=1, user_api="blas")


def _one_thread_task(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` with BLAS held to one thread (what a dask worker runs)."""
    _hold_worker_blas_to_one_thread()
    return fn(*args, **kwargs)


class Engine:
    """Runs the tasks of one pass (base class: in this process, one after the other).

    ``workers`` tasks run at once; ``distributed`` says whether they run in other
    processes (then the driver's memory holds none of them). Every task runs with
    BLAS held to one thread (:func:`one_blas_thread`).
    """

    #: Tasks a pass is split into per worker (a few, so a slow worker does not stall a pass).
    tasks_per_worker = 2
    workers = 1
    distributed = False

    def groups(self, n_items: int) -> int:
        """How many tasks to split ``n_items`` chunks into."""
        return max(1, min(n_items, self.workers * self.tasks_per_worker))

    def run(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            on_result: Callable[[int, Any], None], progress: ProgressCallback | None = None,
            label: str = "pass", shared: dict[str, Any] | None = None) -> None:
        """Run ``fn(*a, **shared)`` for every ``a`` in ``args``; ``on_result(i, result)`` each."""
        kw = shared or {}
        with one_blas_thread():
            for i, a in enumerate(args):
                on_result(i, fn(*a, **kw))
                report(progress, (i + 1) / len(args), f"{label}: {i + 1}/{len(args)} tasks")

    def close(self) -> None:
        """Release what the engine started (nothing here)."""

    def describe(self) -> str:
        return "in this process"


class LocalEngine(Engine):
    """In this process (no dask needed), on a few threads with BLAS held to one thread each.

    Independent tasks on ``threads`` threads (default: the cores, at most 4), each
    calling single-threaded BLAS (threadpoolctl), also with one thread: ``threads``
    is the number of cores a pass uses. On a shared machine OpenBLAS's own threads
    wait for each other after every call (see :mod:`ttcore.decompositions.tucker`).

    Parameters
    ----------
    threads
        Tasks run at once (each holds its own partial result: the plan counts them).
    """

    def __init__(self, threads: int | None = None) -> None:
        self.workers = max(1, threads if threads is not None else min(4, os.cpu_count() or 1))

    def run(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            on_result: Callable[[int, Any], None], progress: ProgressCallback | None = None,
            label: str = "pass", shared: dict[str, Any] | None = None) -> None:
        if self.workers == 1 or len(args) == 1:
            super().run(fn, args, on_result, progress, label, shared)
            return
        kw = shared or {}
        with one_blas_thread(), \
                ThreadPoolExecutor(self.workers, thread_name_prefix="ttbtf-pass") as pool:
            futures = {pool.submit(fn, *a, **kw): i for i, a in enumerate(args)}
            try:
                for n, fut in enumerate(as_completed(futures), start=1):
                    on_result(futures[fut], fut.result())
                    report(progress, n / len(args), f"{label}: {n}/{len(args)} tasks")
            except BaseException:
                for f in futures:
                    f.cancel()
                raise

    def describe(self) -> str:
        return f"in this process ({self.workers} threads)"


class DaskEngine(Engine):
    """dask.distributed: every task of a pass is submitted to a :class:`distributed.Client`.

    Parameters
    ----------
    client
        A connected client (its cluster may be local or remote).
    owned
        Close the client and its cluster in :meth:`close` (when this engine started them).
    """

    distributed = True

    def __init__(self, client: Any, owned: bool = False, cluster: Any = None) -> None:
        self.client, self.owned, self.cluster = client, owned, cluster
        info = client.scheduler_info()
        self.workers = max(1, len(info.get("workers", {})))
        self.address = client.scheduler.address

    def run(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            on_result: Callable[[int, Any], None], progress: ProgressCallback | None = None,
            label: str = "pass", shared: dict[str, Any] | None = None) -> None:
        distributed = require("distributed", "dask tasks")
        # factor matrices go to the cluster once, not once per task; as the result of a
        # task (not scattered data) so the scheduler can make them again if their worker dies
        kw = {k: self.client.submit(_value, v, pure=False) for k, v in (shared or {}).items()}
        # each task holds its worker's BLAS to one thread (the nanny's OPENBLAS_NUM_THREADS=1
        # covers only workers it spawned with its default environment); the key keeps the
        # task's own name, as the dashboard and worker plugins see it
        name = getattr(fn, "__name__", "task")
        futures = [self.client.submit(_one_thread_task, fn, *a, **kw, pure=False,
                                      key=f"{name}-{uuid.uuid4().hex}") for a in args]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for n, fut in enumerate(distributed.as_completed(futures), start=1):
                on_result(index[fut.key], fut.result())
                fut.release()
                report(progress, n / len(futures), f"{label}: {n}/{len(futures)} tasks on "
                       f"{self.workers} workers")
        except BaseException:
            self.client.cancel(futures)
            raise

    def close(self) -> None:
        if self.owned:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()

    def describe(self) -> str:
        return f"dask.distributed at {self.address} ({self.workers} workers)"


def _value(v: Any) -> Any:
    return v


def make_engine(client: Any = None, workers: int | None = None, scheduler: str | None = None,
                memory_per_worker: int | None = None, threads: int | None = None) -> Engine:
    """The engine for a job.

    Parameters
    ----------
    client
        An existing :class:`distributed.Client` (used as it is, not closed).
    workers
        Start a :class:`distributed.LocalCluster` with this many single-threaded
        process workers (closed with the engine).
    scheduler
        Connect to a running scheduler (``tcp://HOST:8786``).
    memory_per_worker
        The LocalCluster's per-worker memory limit (bytes).
    threads
        Threads of a :class:`LocalEngine`.

    Without any of the first three: :class:`LocalEngine` (no dask needed).
    """
    given = sum(x is not None for x in (client, workers, scheduler))
    if given > 1:
        raise ValueError("give at most one of client, workers and scheduler")
    if client is not None:
        return DaskEngine(client)
    if workers is None and scheduler is None:
        return LocalEngine(threads)
    distributed = require("distributed", "--workers / --scheduler")
    if scheduler is not None:
        try:
            c = distributed.Client(scheduler, timeout=10)
        except OSError as exc:
            raise ValueError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
        return DaskEngine(c, owned=True)
    if workers is None or workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       memory_limit=memory_per_worker or "auto",
                                       dashboard_address=None)
    return DaskEngine(distributed.Client(cluster), owned=True, cluster=cluster)
