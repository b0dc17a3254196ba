"""How many BLAS threads an in-core job should use: the cores other processes leave free.

On a shared machine OpenBLAS's own threads wait for each other after every call, so a thread
whose core is busy elsewhere stalls all of them: the same TT-SVD took 10x longer with 2
OpenBLAS threads than with 1 on a loaded 2-core machine (148 s against 15 s). The policy
(:func:`auto_threads`): the cores this process may run on (its affinity) minus the cores
busy with other processes, at least 1 and never more than BLAS is configured for (an
``OPENBLAS_NUM_THREADS=1`` stays 1). "Busy elsewhere" (:func:`busy_elsewhere`) is the
system's CPU time minus this process's over a short window (what runs right now), not
counting processes that give way to this one: those at least :data:`GIVES_WAY_NICE` nice
levels nicer than it (a ``nice -n 19`` job beside a ``nice -n 5`` one gets 4 % of a shared
core, so its core is this job's when it wants it), compared as the scheduler does when
Linux's autogroups are on (:func:`gives_way`: by the groups' nice across sessions). The
1-minute load average is the fallback where that sample cannot be taken: it lags a minute
and counts low-priority work, and a killed job's load once held a 25-minute TT-SVD on an
idle machine to one thread. A core counts as free only when at least 0.7 of it is.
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

__all__ = ["GIVES_WAY_NICE", "PROBE_MIN_VALUES", "BlasThreads", "auto_threads", "autogroup",
           "blas_threads", "busy_elsewhere", "gives_way",
           "check_threads", "configured_threads", "controller", "resolve", "usable_cores"]

#: ``"auto"`` (the policy of this module), a positive count, or ``None`` (BLAS as configured).
BlasThreads = int | Literal["auto"] | None

#: Seconds of the CPU-time sample in :func:`busy_elsewhere`.
SAMPLE_SECONDS = 0.05
#: Processes at least this many nice levels nicer than this one do not count as busy: the
#: scheduler gives them 1/9 or less of a core this process also wants.
GIVES_WAY_NICE = 10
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


def _autogroups_on() -> bool:
    """Whether the kernel groups processes into scheduler autogroups (Linux only)."""
    try:
        with open("/proc/sys/kernel/sched_autogroup_enabled", encoding="ascii") as fh:
            return fh.read().strip() == "1"
    except OSError:
        return False


def autogroup(pid: int | str = "self", *, enabled: bool | None = None
              ) -> tuple[str, int] | None:
    """Linux's scheduler autogroup of a process and that group's nice (``None`` when the
    kernel groups no processes this way or does not say; ``enabled``: that setting, when
    the caller has read it already). With autogroups on (the default of many desktop
    kernels) the scheduler first shares the cores between the groups - one per session -
    by the groups' nice, and a process's own nice only counts within its group: a
    ``nice -n 19`` job started from another terminal does not give way."""
    if not (_autogroups_on() if enabled is None else enabled):
        return None
    try:
        with open(f"/proc/{pid}/autogroup", encoding="ascii") as fh:
            name, _, nice = fh.read().split()  # "/autogroup-13 nice 0"
        return name, int(nice)
    except (OSError, ValueError):
        return None


def gives_way(nice: int, group: tuple[str, int] | None, own_nice: int,
              own_group: tuple[str, int] | None) -> bool:
    """Whether a process at ``nice`` in autogroup ``group`` gives way to this one: at least
    :data:`GIVES_WAY_NICE` levels nicer, compared within one group (or with no groups) and
    by the groups' nice across two."""
    if own_group is not None and group is not None and group[0] != own_group[0]:
        return group[1] >= own_group[1] + GIVES_WAY_NICE
    if (own_group is None) != (group is None):
        return False  # one side's group unknown: assume it competes
    return nice >= own_nice + GIVES_WAY_NICE


def _cpu_snapshot(own_nice: int) -> tuple[float, float, dict[int, float]]:
    """Busy CPU seconds so far: the system's, this process's, and each process's that gives
    way to this one (pid -> seconds; :func:`gives_way`)."""
    import psutil

    system = psutil.cpu_times()
    idle = ("idle", "iowait", "guest", "guest_nice")  # guest time is counted in user too
    used = sum(getattr(system, f) for f in system._fields if f not in idle)
    me = psutil.Process()
    own = me.cpu_times()
    grouped = _autogroups_on()
    own_group = autogroup(enabled=grouped)
    lower: dict[int, float] = {}
    for proc in psutil.process_iter(["nice", "cpu_times"]):
        nice, times = proc.info["nice"], proc.info["cpu_times"]
        if proc.pid == me.pid or nice is None or times is None \
                or (own_group is None and nice < own_nice + GIVES_WAY_NICE):
            continue
        group = autogroup(proc.pid, enabled=grouped) if own_group else None
        if gives_way(nice, group, own_nice, own_group):
            lower[proc.pid] = times.user + times.system
    return used, own.user + own.system, lower


def busy_elsewhere(sample: float = SAMPLE_SECONDS) -> float:
    """Cores busy with other processes that compete with this one: the system's busy CPU
    time over ``sample`` seconds minus this process's and minus that of the processes
    which give way to it (psutil). Where no sample can be taken (``sample <= 0``, no
    psutil) the 1-minute load average minus one (this process's own thread)."""
    try:
        import psutil  # noqa: F401
    except ImportError:  # pragma: no cover - psutil is a dependency
        sample = 0.0
    if sample <= 0:
        return max(0.0, os.getloadavg()[0] - 1.0) if hasattr(os, "getloadavg") else 0.0
    own_nice = os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else 0
    used0, own0, lower0 = _cpu_snapshot(own_nice)
    t0 = time.monotonic()
    time.sleep(sample)
    used1, own1, lower1 = _cpu_snapshot(own_nice)
    elapsed = max(time.monotonic() - t0, 1e-9)
    gave_way = sum(t - lower0[pid] for pid, t in lower1.items() if pid in lower0)
    return max(0.0, (used1 - used0) - (own1 - own0) - gave_way) / elapsed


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
