"""benchmarks/bench_scale.py's checks and time model (the benchmark itself runs for hours)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zarr")

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_scale.py"
_spec = importlib.util.spec_from_file_location("bench_scale", _PATH)
assert _spec is not None and _spec.loader is not None
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def _row(name: str, ranks: list[int], error: float, rss: int) -> dict:
    return {"variant": name, "ranks": ranks, "error": error, "peak_rss_bytes": rss}


def test_compare_states_equality_and_budget() -> None:
    rows = [_row("in-core", [1, 5, 4, 3, 2, 1], 0.0499, 9000),
            _row("streamed", [1, 5, 4, 3, 2, 1], 0.0499 + 4e-7, 900),
            _row("LocalCluster(2)", [1, 5, 4, 3, 2, 1], 0.0499 - 2e-7, 800)]
    out = bench.compare(rows, budget=1000)
    assert out["equal"] and out["same_ranks"] and out["streamed_within_budget"]
    assert out["max_error_difference"] == pytest.approx(4e-7)

    rows[2]["error"] = 0.0499 + 2e-6  # an error off by more than 1e-6
    assert not bench.compare(rows, 1000)["equal"]
    rows[2] = _row("LocalCluster(2)", [1, 5, 4, 4, 2, 1], 0.0499, 800)  # another rank
    assert not bench.compare(rows, 1000)["same_ranks"]
    rows[2] = _row("LocalCluster(2)", [1, 5, 4, 3, 2, 1], 0.0499, 1001)  # over the budget
    out = bench.compare(rows, 1000)
    assert out["equal"] and not out["streamed_within_budget"]
    rows[2] = {"variant": "LocalCluster(2)", "failed": "boom", "peak_rss_bytes": 10}
    out = bench.compare(rows, 1000)
    assert not out["all_ran"] and not out["equal"]  # a failed contender is not "equal"


def test_fit_model_recovers_the_coefficients_and_reports_residuals() -> None:
    values, cores = 1e8, 2
    t0, t_chunk, t_value = 3.0, 0.05, 2e-8
    points = []
    for tile, chunks in ((8, 144), (16, 36), (32, 9)):
        for workers in (1, 2, 4):  # 4 workers on 2 cores share like 2
            t = t0 + (t_chunk * chunks + t_value * values) / min(workers, cores)
            points.append({"engine": "dask", "tile": [tile, tile], "chunks": chunks,
                           "workers": workers, "seconds": t * (1.01 if tile == 8 else 1.0)})
    fit = bench.fit_model(points, values, cores)["dask"]
    assert fit["fitted"] and fit["points"] == 9
    assert fit["t_value_ns"] == pytest.approx(t_value * 1e9, rel=0.05)
    assert fit["t0_s"] == pytest.approx(t0, rel=0.1)
    assert fit["t_chunk_s"] == pytest.approx(t_chunk, rel=0.1)
    assert 0 < fit["max_rel_residual"] < 0.02
    assert len(fit["residuals"]) == 9
    text = bench.model_table({"dask": fit})
    assert "t_chunk = " in text and len(text.splitlines()) == 2 + 9  # every point listed
    # one worker count only: t0 and t_value cannot be told apart
    one = [p for p in points if p["workers"] == 1]
    assert not bench.fit_model(one, values, cores)["dask"]["fitted"]


def test_variants_agree_on_a_small_store(tmp_path: Path) -> None:
    """In-core and streamed contenders of the quarter part: same ranks, errors within 1e-6."""
    store = tmp_path / "s.zarr"
    bench.generate(store, 8, tile=4)
    st = bench.variant("streamed", str(store), "200MB", 2000)
    for name in ("in-core", bench.IN_CORE_BLAS1):
        inc = bench.variant(name, str(store), "200MB", 2000)
        assert inc["ranks"] == st["ranks"]
        assert math.isclose(inc["error"], st["error"], abs_tol=1e-6)
    assert 0 < st["error"] <= 0.05
    assert np.all(np.array(st["ranks"]) >= 1)


def test_fit_own_cores_recovers_the_cpu_terms_and_states_the_slowdown() -> None:
    """From task and driver CPU times: the constants back, and a point that waited (its wall
    time twice the model's on cores of its own) shows a slowdown of 2."""
    values, cores = 1e8, 2
    t_value, t_chunk, t_task, t0 = 2e-8, 0.05, 0.3, 1.5
    points = []
    for chunks in (576, 144, 36, 16):
        for workers in (1, 2):
            tasks = 6 * workers
            task_cpu = t_value * values + t_chunk * chunks + t_task * tasks
            own = t0 + task_cpu / workers
            points.append({"engine": "local", "tile": [96 // int(chunks ** 0.5)] * 2,
                           "chunks": chunks, "workers": workers, "tasks": tasks,
                           "work_cpu_s": task_cpu, "serial_cpu_s": t0,
                           "seconds": own * (2.0 if chunks == 16 else 1.0)})
    f = bench.fit_own_cores(points, values, cores)["local"]
    assert f["fitted"] and f["points"] == 8
    assert f["t_value_ns"] == pytest.approx(20.0, rel=1e-6)
    assert f["t_chunk_ms"] == pytest.approx(50.0, rel=1e-6)
    assert f["t_task_ms"] == pytest.approx(300.0, rel=1e-6)
    slow = {(r["chunks"], r["workers"]): r["slowdown"] for r in f["rows"]}
    assert slow[(16, 1)] == pytest.approx(2.0) and slow[(576, 2)] == pytest.approx(1.0)
    assert "t_task = 300 ms" in bench.own_cores_table({"local": f})
    # one worker count only: the per-task term cannot be told from the value term
    assert not bench.fit_own_cores([p for p in points if p["workers"] == 1], values,
                                   cores)["local"]["fitted"]


def test_blas_probe_times_one_and_two_threads_alternately() -> None:
    out = bench.blas_probe(rows=500, repeat=1)
    for n in (1, 2):
        runs = out[f"threads_{n}"]
        assert len(runs) == 2 and all(r["wall_s"] > 0 and r["cpu_s"] >= 0 for r in runs)
    assert out["rows"] == 500
