"""The BLAS thread policy of the in-core jobs (ttcore.linalg.threads), forced by its probes."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from ttcore import tt_svd
from ttcore.linalg import threads


def _blas_counts() -> set[int]:
    return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


@pytest.mark.parametrize("cores,busy,configured,want", [
    (2, 0.0, 2, 2),    # idle 2-core machine: both cores
    (2, 0.2, 2, 2),    # a little noise still leaves 1.8 cores
    (2, 0.5, 2, 1),    # a core half busy elsewhere is not free
    (2, 1.0, 2, 1),    # one core busy: one thread
    (2, 7.0, 2, 1),    # load 8 on 2 cores: never fewer than 1
    (8, 3.0, 8, 5),
    (8, 0.0, 1, 1),    # OPENBLAS_NUM_THREADS=1 is never raised
    (8, 0.0, 4, 4),
])
def test_auto_threads_takes_the_cores_left_free(cores, busy, configured, want):
    assert threads.auto_threads(cores=cores, busy=busy, configured=configured) == want


def test_without_a_sample_the_load_average_counts_this_process_once(monkeypatch):
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (3.5, 0.0, 0.0))
    assert threads.busy_elsewhere(sample=0) == pytest.approx(2.5)
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (0.4, 0.0, 0.0))
    assert threads.busy_elsewhere(sample=0) == 0.0


def _forced_snapshots(monkeypatch, *snapshots, seconds: float = 1.0) -> None:
    """busy_elsewhere's two CPU snapshots and its clock, forced."""
    queue = list(snapshots)
    clock = iter([100.0, 100.0 + seconds])
    monkeypatch.setattr(threads, "_cpu_snapshot", lambda own_nice: queue.pop(0))
    monkeypatch.setattr(threads.time, "monotonic", lambda: next(clock))
    monkeypatch.setattr(threads.time, "sleep", lambda s: None)
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (9.0, 9.0, 9.0))  # never read


def test_busy_elsewhere_is_the_sample_minus_this_process(monkeypatch):
    # 1.9 busy core-seconds in a second, 0.6 of them this process's: 1.3 cores elsewhere
    _forced_snapshots(monkeypatch, (10.0, 2.0, {}), (11.9, 2.6, {}))
    assert threads.busy_elsewhere() == pytest.approx(1.3)
    _forced_snapshots(monkeypatch, (10.0, 2.0, {}), (11.9, 2.6, {}))
    assert threads.auto_threads(cores=2, configured=2) == 1


def test_processes_that_give_way_do_not_count_as_busy(monkeypatch):
    # a nice-19 job took 0.95 s of the 1.0 busy: its core is free for this job. A process
    # seen at one end of the window only (started or ended in it) is not discounted.
    _forced_snapshots(monkeypatch, (10.0, 2.0, {41: 5.0, 42: 1.0}),
                      (11.0, 2.0, {41: 5.95, 43: 0.3}))
    assert threads.busy_elsewhere() == pytest.approx(0.05)
    _forced_snapshots(monkeypatch, (10.0, 2.0, {41: 5.0, 42: 1.0}),
                      (11.0, 2.0, {41: 5.95, 43: 0.3}))
    assert threads.auto_threads(cores=2, configured=2) == 2


@pytest.mark.parametrize("nice,group,own_nice,own_group,want", [
    (19, None, 5, None, True),                       # no autogroups: nice decides
    (14, None, 5, None, False),                      # 9 levels nicer is not enough
    (19, ("/autogroup-7", 0), 5, ("/autogroup-7", 0), True),    # one group: nice decides
    (19, ("/autogroup-8", 0), 5, ("/autogroup-7", 0), False),   # another session competes
    (0, ("/autogroup-8", 15), 0, ("/autogroup-7", 0), True),    # ... unless its group is nicer
    (19, None, 5, ("/autogroup-7", 0), False),      # its group unknown: assume it competes
])
def test_nicer_processes_give_way_as_the_scheduler_sees_them(nice, group, own_nice,
                                                             own_group, want):
    assert threads.gives_way(nice, group, own_nice, own_group) is want


def test_autogroups_are_read_when_the_kernel_has_them():
    group = threads.autogroup()
    try:
        with open("/proc/sys/kernel/sched_autogroup_enabled", encoding="ascii") as fh:
            enabled = fh.read().strip() == "1"
    except OSError:
        enabled = False
    if enabled:
        assert group is not None and group[0].startswith("/autogroup-")
    else:
        assert group is None
    assert threads.autogroup(2 ** 31 - 1) is None  # no such process


def test_the_snapshot_lists_processes_by_priority():
    """A real child at this process's priority competes; one GIVES_WAY_NICE nicer gives way."""
    import subprocess
    import sys

    own = os.getpriority(os.PRIO_PROCESS, 0)
    if own + threads.GIVES_WAY_NICE > 19:
        pytest.skip(f"this process runs at nice {own}: no nicer level is left to test")
    code = "import time; time.sleep(30)"
    same = subprocess.Popen([sys.executable, "-c", code])
    nicer = subprocess.Popen([sys.executable, "-c", code],
                             preexec_fn=lambda: os.nice(threads.GIVES_WAY_NICE))
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # until the child has applied its nice
            if os.getpriority(os.PRIO_PROCESS, nicer.pid) == own + threads.GIVES_WAY_NICE:
                break
            time.sleep(0.01)
        used, mine, lower = threads._cpu_snapshot(own)
        assert used > 0 and mine > 0
        assert nicer.pid in lower and same.pid not in lower and os.getpid() not in lower
    finally:
        same.kill()
        nicer.kill()
        same.wait()
        nicer.wait()
    assert threads.busy_elsewhere(sample=0.01) >= 0.0  # the real probe runs


def _forced_tt_svd(monkeypatch, busy: float, **kwargs) -> list[int]:
    """tt_svd on a large enough input with the load probe forced; the BLAS counts seen."""
    seen: list[int] = []
    monkeypatch.setattr(threads, "busy_elsewhere", lambda sample=0.05: busy)
    monkeypatch.setattr(threads, "usable_cores", lambda: 2)
    monkeypatch.setattr(threads, "configured_threads", lambda: 2)
    monkeypatch.setattr(threads, "PROBE_MIN_VALUES", 100)
    from ttcore.decompositions.tt import svd as ttsvd

    real = ttsvd._tt_svd

    def spy(*args, **kw):
        seen.extend(_blas_counts())
        return real(*args, **kw)

    monkeypatch.setattr(ttsvd, "_tt_svd", spy)
    a = np.random.default_rng(0).standard_normal((6, 7, 8))
    tt_svd(a, 0.1, **kwargs)
    return seen


def test_tt_svd_runs_on_the_free_cores_and_restores_the_count(monkeypatch):
    before = _blas_counts()
    assert _forced_tt_svd(monkeypatch, busy=1.0) == [1]  # a loaded 2-core machine: 1
    assert _blas_counts() == before
    assert set(_forced_tt_svd(monkeypatch, busy=0.0)) == {2}  # idle: both cores
    assert _blas_counts() == before


def test_tt_svd_threads_are_overridable(monkeypatch):
    assert set(_forced_tt_svd(monkeypatch, busy=1.0, threads=2)) == {2}  # the caller's count
    before = _blas_counts()
    assert set(_forced_tt_svd(monkeypatch, busy=1.0, threads=None)) == before  # untouched


def test_small_jobs_take_one_thread_without_probing(monkeypatch):
    monkeypatch.setattr(threads, "busy_elsewhere",
                        lambda sample=0.05: pytest.fail("probed a small job"))
    assert threads.resolve("auto", values=threads.PROBE_MIN_VALUES - 1) == 1


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "all"])
def test_bad_thread_counts_are_refused(bad):
    with pytest.raises(ValueError, match="threads must be"):
        tt_svd(np.ones((3, 4)), 0.1, threads=bad)


def test_the_loaded_libraries_are_scanned_once(monkeypatch):
    """Limits reuse one controller: a threadpool_limits per job rescanned every loaded
    library (0.8 MB and milliseconds once Qt and VTK are loaded)."""
    made = []

    class Counting(threads.ThreadpoolController):
        def __init__(self) -> None:
            made.append(1)
            super().__init__()

    monkeypatch.setattr(threads, "ThreadpoolController", Counting)
    monkeypatch.setattr(threads, "_CONTROLLER", None)
    before = _blas_counts()
    for n in (1, 2, 1):
        with threads.blas_threads(n) as got:
            assert got == n and _blas_counts() == {n}
        assert _blas_counts() == before
    threads.configured_threads()
    assert made == [1]
