"""How many BLAS threads an in-core job should use: the cores other processes leave free.

On a shared machine OpenBLAS's own threads wait for each other after every call, so a thread
whose core is busy elsewhere stalls all of them: the same TT-SVD took 10x longer with 2
OpenBLAS threads than with 1 on a loaded 2-core machine (148 s against 15 s). The policy
(:func:`auto_threads`): the cores this process may run on (its affinity) minus the cores
busy with other processes, at least 1 and never more than BLAS is configured for (an
``OPENBLAS_NUM_THREADS=1`` stays 1). "Busy elsewhere" is the larger of two probes
(:func:`busy_elsewhere`): the system's CPU time minus this process's over a short window
(what runs right now) and the 1-minute load average minus this process's own runnable
thread (what has been queueing). A core counts as free only when at least 0.7 of it is.
Jobs below :data:`PROBE_MIN_VALUES` values take one thread without probing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

from threadpoolctl import ThreadpoolController

__all__ = ["PROBE_MIN_VALUES", "BlasThreads", "auto_threads", "blas_threads", "busy_elsewhere",
           "check_threads", "configured_threads", "controller", "resolve", "usable_cores"]

#: ``"auto"`` (the policy of this module), a positive count, or ``None`` (BLAS as configured).
BlasThreads = int | Literal["auto"] | None

#: Seconds of the CPU-time sample in :func:`busy_elsewhere`.
SAMPLE_SECONDS = 0.05
#: Jobs on fewer values than this run on one BLAS thread without probing: their products are
#: too small for threads to pay, and the probe would cost a large part of the job.
PROBE_MIN_VALUES = 1 << 24


_CONTROLLER: ThreadpoolController | None = None


def controller() -> ThreadpoolController:
    """This process's threadpoolctl controller, made once.

    Each ``threadpool_limits``/``threadpool_info`` call scans every loaded shared library
    again: 0.12 MB of allocations with numpy and scipy alone, 0.8 MB and milliseconds
    once Qt and VTK are loaded (the desktop app). The BLAS libraries are loaded with
    numpy and scipy, before ttcore's first job, so one scan sees them all.
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def busy_elsewhere(sample: float = SAMPLE_SECONDS) -> float:
    """Cores busy with other processes: the larger of the system's busy CPU time minus this
    process's over ``sample`` seconds (psutil; skipped when unavailable or ``sample <= 0``)
    and the 1-minute load average minus one (this process's own thread)."""
    busy = 0.0
    if hasattr(os, "getloadavg"):
        busy = max(0.0, os.getloadavg()[0] - 1.0)
    if sample > 0:
        try:
            import psutil
        except ImportError:  # pragma: no cover - psutil is a dependency
            return busy
        me = psutil.Process()
        sys0, own0, t0 = psutil.cpu_times(), me.cpu_times(), time.monotonic()
        time.sleep(sample)
        sys1, own1, t1 = psutil.cpu_times(), me.cpu_times(), time.monotonic()
        idle = ("idle", "iowait")
        used = sum(getattr(sys1, f) - getattr(sys0, f) for f in sys1._fields if f not in idle
                   and f not in ("guest", "guest_nice"))  # guest time is counted in user too
        own = (own1.user - own0.user) + (own1.system - own0.system)
        busy = max(busy, (used - own) / max(t1 - t0, 1e-9))
    return busy


def configured_threads() -> int:
    """The BLAS thread count as configured now (the largest over the loaded BLAS libraries;
    the usable cores when threadpoolctl finds none)."""
    counts = [d["num_threads"] for d in controller().info() if d.get("user_api") == "blas"]
    return max(counts) if counts else usable_cores()


def auto_threads(cores: int | None = None, busy: float | None = None,
                 configured: int | None = None) -> int:
    """The policy: free cores (``cores - busy``, a core free when 0.7 of it is), at least 1,
    at most ``configured``. Each argument defaults to its probe (:func:`usable_cores`,
    :func:`busy_elsewhere`, :func:`configured_threads`)."""
    cores = usable_cores() if cores is None else cores
    busy = busy_elsewhere() if busy is None else busy
    configured = configured_threads() if configured is None else configured
    free = int(math.floor(cores - busy + 0.3))
    return max(1, min(free, configured, cores))


def resolve(threads: BlasThreads, values: int | None = None) -> int | None:
    """The thread count a job on ``values`` values asking for ``threads`` gets (``None``:
    leave BLAS alone); ``"auto"`` below :data:`PROBE_MIN_VALUES` values is 1."""
    check_threads(threads)
    if threads is None:
        return None
    if threads == "auto":
        return 1 if values is not None and values < PROBE_MIN_VALUES else auto_threads()
    return int(threads)


def check_threads(threads: BlasThreads) -> None:
    """Raise ``ValueError`` unless ``threads`` is ``"auto"``, a positive integer or ``None``."""
    if threads is None or (isinstance(threads, str) and threads == "auto"):
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be 'auto', a positive integer or None, got {threads!r}")


@contextmanager
def blas_threads(threads: BlasThreads, values: int | None = None) -> Iterator[int | None]:
    """Run the block with BLAS held to ``resolve(threads, values)`` threads (restored
    afterwards); yields the count (``None``: BLAS as configured)."""
    n = resolve(threads, values)
    if n is None:
        yield None
        return
    with controller().limit(limits=n, user_api="blas"):
        yield n
