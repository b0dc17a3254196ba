"""The BLAS thread policy of the in-core jobs (ttcore.linalg.threads), forced by its probes."""

from __future__ import annotations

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


def test_busy_elsewhere_is_the_larger_probe_and_the_load_counts_this_process_once(monkeypatch):
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (3.5, 0.0, 0.0))
    assert threads.busy_elsewhere(sample=0) == pytest.approx(2.5)
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (0.4, 0.0, 0.0))
    assert threads.busy_elsewhere(sample=0) == 0.0
    assert threads.busy_elsewhere(sample=0.01) >= 0.0  # the CPU-time sample runs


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
