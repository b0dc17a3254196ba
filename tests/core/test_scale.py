"""Chunked BTF stores and the streamed / distributed decompositions (ttcore.scale)."""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import ttcore
from ttcore.btf import Directions, zarrstore
from ttcore.scale import (
    BudgetError,
    LocalEngine,
    parse_size,
    plan_tt,
    tt_svd_store,
    tucker_store,
)
from ttcore.scale import batch as batch_mod

zarr = pytest.importorskip("zarr")

SHAPE = (16, 16, 3, 24, 24)


def _dirs(n: int) -> Directions:
    return Directions(np.linspace(0.0, 75.0, n), np.linspace(0.0, 300.0, n))


def _tt_tensor(rng: np.random.Generator) -> np.ndarray:
    """A TT of ranks (4, 5, 4, 3) plus noise 1e-3: every rank at eps 0.01 is set by a clear gap."""
    ranks = (1, 4, 5, 4, 3, 1)
    cores = [rng.standard_normal((ranks[k], n, ranks[k + 1])) for k, n in enumerate(SHAPE)]
    a = cores[0]
    for c in cores[1:]:
        a = np.tensordot(a, c, axes=([-1], [0]))
    a = a.reshape(SHAPE)
    a = a + 1e-3 * np.linalg.norm(a) / math.sqrt(a.size) * rng.standard_normal(SHAPE)
    return a.astype(np.float32)


def _tucker_tensor(rng: np.random.Generator) -> np.ndarray:
    """Orthogonally decomposable: HOSVD is HOOI's fixed point, so any init gives the same."""
    k = 6
    q = [np.linalg.qr(rng.standard_normal((n, k)))[0] if n >= k else None for n in SHAPE]
    sig = 2.0 ** -np.arange(k)
    a = np.zeros(SHAPE)
    colour = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    for i in range(k):
        vecs = [q[0][:, i], q[1][:, i], colour[:, i % 3], q[3][:, i], q[4][:, i]]
        a += sig[i] * np.einsum("a,b,c,d,e->abcde", *vecs)
    return a.astype(np.float32)


def _store(tmp_path: Path, a: np.ndarray, name: str = "a.zarr", tile: int = 4
           ) -> zarrstore.BTFStore:
    return zarrstore.write_store(tmp_path / name, a.shape, a.dtype,
                                 lambda t: a[t.x0:t.x1, t.y0:t.y1], views=_dirs(a.shape[3]),
                                 lights=_dirs(a.shape[4]), encoding="linear", name="test",
                                 provenance={"generator": "test", "seed": np.int64(3)},
                                 tile=tile)


# ---- the store -------------------------------------------------------------------------


def test_store_round_trip(tmp_path, rng):
    btf = ttcore.btf.default(size=10)
    facts = zarrstore.save_zarr(btf, tmp_path / "m.zarr", tile=4)
    assert facts["tiles"] == 9 and facts["raw_bytes"] == btf.data.nbytes
    back = ttcore.btf.load(tmp_path / "m.zarr")
    assert np.array_equal(back.data, btf.data)
    assert back.views == btf.views and back.lights == btf.lights
    assert (back.name, back.encoding) == (btf.name, btf.encoding)
    cut = ttcore.btf.load(tmp_path / "m.zarr", crop=(slice(1, 9), slice(2, 10)), step=3)
    assert np.array_equal(cut.data, btf.crop(x=slice(1, 9), y=slice(2, 10), step=3).data)
    # readable by any zarr v3 reader: chunks along x, y only, names and metadata in attributes
    raw = zarr.open_array(str(tmp_path / "m.zarr"), mode="r")
    assert raw.metadata.zarr_format == 3
    assert raw.chunks == (4, 4, *btf.shape[2:])
    assert raw.metadata.dimension_names == ("x", "y", "c", "v", "l")
    meta = dict(raw.attrs)["ttbtf"]
    assert meta["format"] == zarrstore.FORMAT and meta["encoding"] == "srgb8"
    assert len(meta["views"]["theta"]) == btf.shape[3]


def test_store_write_failure_leaves_nothing(tmp_path, rng):
    a = rng.random((8, 8, 3, 4, 4), dtype=np.float32)

    def fill(t):
        if t.x0 > 0:
            raise RuntimeError("source failed")
        return a[t.x0:t.x1, t.y0:t.y1]

    with pytest.raises(RuntimeError):
        zarrstore.write_store(tmp_path / "b.zarr", a.shape, a.dtype, fill, views=_dirs(4),
                              lights=_dirs(4), tile=4)
    assert list(tmp_path.iterdir()) == []


def test_store_refuses_foreign_arrays(tmp_path):
    zarr.create_array(store=str(tmp_path / "x.zarr"), shape=(4, 4), dtype="uint8")
    with pytest.raises(ttcore.btf.BTFFormatError, match="ttbtf BTF metadata"):
        ttcore.btf.load(tmp_path / "x.zarr")


def test_parse_size():
    assert parse_size("24MB") == 24 * 10**6
    assert parse_size("6GB") == 6 * 10**9
    assert parse_size("1.5GiB") == int(1.5 * 2**30)
    assert parse_size(1000) == 1000
    for bad in ("six", "-1GB", "0", "3 parsecs"):
        with pytest.raises(ValueError, match="memory|positive"):
            parse_size(bad)


# ---- streamed decompositions equal the in-core ones -------------------------------------


_PEAK_SCRIPT = """
import sys, tracemalloc
import numpy as np
from ttcore.btf import zarrstore
from ttcore.scale import LocalEngine, tt_svd_store, tucker_store
st = zarrstore.open_store(sys.argv[1])
job = lambda: eval(sys.argv[2])
job()  # warm: the store opened, zarr's codecs and event loop started
peaks = []
for _ in range(2):
    tracemalloc.start()
    job()
    peaks.append(tracemalloc.get_traced_memory()[1])
    tracemalloc.stop()
print(min(peaks))
"""


def _job_peak(store: Path, job: str) -> int:
    """The peak bytes Python and numpy allocate while ``job`` (an expression of ``st``) runs.

    Measured with tracemalloc in a fresh interpreter: tracemalloc counts every thread's
    allocations, and in the whole suite the earlier tests leave threads and caches behind
    (the app's, zarr's, tqdm's) whose allocations landed inside the window (0.7 MB of a 0.44 MB
    budget, on a fresh clone only), so only a process of its own measures the job alone.
    The smaller peak of two traced runs: the interpreter's own tables grow now and then and
    stay grown (seen: the interned-string dict, which pathlib feeds with every chunk key),
    so such a step lands in one run at most, while what the job allocates recurs every run.
    """
    import subprocess

    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", _PEAK_SCRIPT, str(store), job], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return int(done.stdout.split()[-1])


def test_streamed_tt_equals_in_core_at_a_quarter_budget(tmp_path, rng):
    a = _tt_tensor(rng)
    st = _store(tmp_path, a, tile=2)
    budget = st.nbytes // 4
    job = f"tt_svd_store(st, 0.01, memory={budget}, engine=LocalEngine(1), dtype=np.float64)"
    assert _job_peak(st.path, job) <= budget  # never holds more than the budget
    assert _job_peak(st.path, "st.to_btf()") > st.nbytes > budget  # reading it whole would not
    tt = tt_svd_store(st, 0.01, memory=budget, engine=LocalEngine(1), dtype=np.float64)
    ref = ttcore.tt_svd(a.astype(np.float64), 0.01, dtype=np.float64)
    assert tt.ranks == ref.ranks == (4, 5, 4, 3)
    assert abs(tt.error - ref.error) <= 1e-6
    true = np.linalg.norm(tt.full() - a) / np.linalg.norm(a)
    assert abs(tt.error - true) <= 1e-6
    plan = plan_tt(st, 0.01, memory=budget, local_tasks=1)
    assert plan.fits and plan.peak <= budget and plan.passes == 3


def test_streamed_tt_replans_the_width_of_c_once_the_last_rank_is_known(tmp_path, rng):
    """The plan caps r_3 for the largest r_4 the budget allows; once pass 1 has found r_4 = 3
    the Gram is smaller and C may be wider: the job reaches eps instead of capping r_3."""
    a = _tt_tensor(rng)
    st = _store(tmp_path, a)
    budget = 780_000
    cap4, cap3 = plan_tt(st, 0.01, memory=budget, local_tasks=1).rank_caps.values()
    assert cap4 >= 3 and cap3 < 4  # planned for r_4 = cap4, C could not hold rank 4
    with warnings.catch_warnings():
        warnings.simplefilter("error", ttcore.ToleranceWarning)
        tt = tt_svd_store(st, 0.01, memory=budget, engine=LocalEngine(1), dtype=np.float64)
    job = f"tt_svd_store(st, 0.01, memory={budget}, engine=LocalEngine(1), dtype=np.float64)"
    assert _job_peak(st.path, job) <= budget
    assert tt.ranks == (4, 5, 4, 3) and not tt.rank_capped and tt.error <= 0.01


def test_streamed_tt_float32_meets_eps(tmp_path, rng):
    a = _tt_tensor(rng)
    st = _store(tmp_path, a)
    tt = tt_svd_store(st, 0.01, engine=LocalEngine(2))
    assert tt.ranks == (4, 5, 4, 3) and tt.cores[0].dtype == np.float32
    true = np.linalg.norm(tt.full() - a) / np.linalg.norm(a)
    assert tt.error <= 0.01 and abs(tt.error - true) <= 1e-4


def test_streamed_tucker_equals_in_core_at_a_quarter_budget(tmp_path, rng):
    a = _tucker_tensor(rng)
    st = _store(tmp_path, a, tile=1)  # a stripe of tiles covers x or y whole: 1/16 of the data
    budget = st.nbytes // 4
    ranks = (4, 4, 3, 4, 4)
    job = f"tucker_store(st, ranks={ranks}, iters=1, memory={budget}, engine=LocalEngine(1))"
    assert _job_peak(st.path, job) <= budget
    tk = tucker_store(st, ranks=ranks, iters=1, memory=budget, engine=LocalEngine(1))
    ref = ttcore.tucker(a.astype(np.float64), ranks=ranks, iters=1)
    assert tk.ranks == ref.ranks == ranks
    assert abs(tk.error - ref.error) <= 1e-6
    true = np.linalg.norm(tk.full() - a) / np.linalg.norm(a)
    assert abs(tk.error - true) <= 1e-5
    # with eps the ranks come from the HOSVD's Grams (the in-core rule is the sequentially
    # truncated HOSVD, which needs the projected tensor in memory): the bound holds, exactly
    tk = tucker_store(st, eps=0.1, iters=1, memory=budget, engine=LocalEngine(1))
    true = np.linalg.norm(tk.full() - a) / np.linalg.norm(a)
    assert tk.error <= 0.1 and abs(tk.error - true) <= 1e-5
    ref = ttcore.tucker(a.astype(np.float64), ranks=tk.ranks, iters=1)
    assert abs(tk.error - ref.error) <= 1e-6


def test_budget_too_small_is_refused_before_any_work(tmp_path, rng, monkeypatch):
    st = _store(tmp_path, _tt_tensor(rng))
    from ttcore.scale import kernels

    def never(*a, **k):
        raise AssertionError("a pass ran")

    for name in ("tt_gram_last", "tucker_hosvd"):
        monkeypatch.setattr(kernels, name, never)
    with pytest.raises(BudgetError, match=r"needs at least .* but the budget is 2 kiB") as exc:
        tt_svd_store(st, 0.05, memory=2048)
    assert exc.value.plan.peak > 2048 and exc.value.plan.passes == 3
    # the cause alone in a headline, the numbers and the remedy as details (for a long message)
    assert exc.value.headline.startswith("streamed TT-SVD of ")
    assert exc.value.headline.endswith("but the budget is 2 kiB")
    assert [d.split(":")[0] for d in exc.value.details[:1]] == ["largest part"]
    assert "3 passes" in exc.value.details[1] and "raise --memory" in exc.value.details[2]
    with pytest.raises(BudgetError, match="needs at least"):
        tucker_store(st, ranks=4, memory=2048)


def test_streamed_order_must_keep_chunks_whole(tmp_path, rng):
    st = _store(tmp_path, _tt_tensor(rng))
    with pytest.raises(ValueError, match="last two modes"):
        tt_svd_store(st, 0.05, order=(2, 3, 4, 0, 1))


def test_missing_extra_is_one_line(monkeypatch):
    import importlib

    from ttcore import _extras

    real = importlib.import_module

    def fake(name, *a):
        if name == "distributed":
            raise ImportError("no module")
        return real(name, *a)

    monkeypatch.setattr(importlib, "import_module", fake)
    with pytest.raises(_extras.MissingExtraError) as exc:
        ttcore.scale.make_engine(workers=2)
    assert "pip install 'ttbtf[scale]'" in str(exc.value) and "\n" not in str(exc.value)


def _blas_threads() -> set[int]:
    """The thread counts of every BLAS loaded in this process (numpy's and scipy's)."""
    from threadpoolctl import threadpool_info

    return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


def test_every_engine_runs_its_tasks_on_one_blas_thread():
    """A worker is one core: inside every task BLAS has one thread, whatever the process had
    (forced to 2 here, so the test fails if the limit is not applied), ``LocalEngine(1)``
    included, on the calling thread and on the pool's; afterwards the process has 2 again."""
    from threadpoolctl import threadpool_limits

    from ttcore.scale import Engine

    with threadpool_limits(limits=2, user_api="blas"):
        assert _blas_threads() == {2}  # the condition tested: outside a pass, 2 threads
        for eng in (Engine(), LocalEngine(1), LocalEngine(2)):
            seen: dict[int, set[int]] = {}
            eng.run(_blas_threads, [()] * 4, seen.__setitem__)
            assert seen == {i: {1} for i in range(4)}, eng.describe()
            assert _blas_threads() == {2}, eng.describe()  # restored after the pass


# ---- dask.distributed ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_local_cluster_gives_the_same_result(tmp_path, rng, client):
    a = _tt_tensor(rng)
    st = _store(tmp_path, a)
    local = tt_svd_store(st, 0.01, engine=LocalEngine(1), dtype=np.float64)
    dist = tt_svd_store(st, 0.01, client=client, dtype=np.float64)
    assert dist.ranks == local.ranks
    assert abs(dist.error - local.error) <= 1e-12
    for c1, c2 in zip(dist.cores, local.cores, strict=True):
        np.testing.assert_allclose(c1, c2, rtol=0, atol=1e-9)
    tk = tucker_store(st, ranks=(4, 4, 3, 3, 3), client=client)
    tk_local = tucker_store(st, ranks=(4, 4, 3, 3, 3), engine=LocalEngine(1))
    assert abs(tk.error - tk_local.error) <= 1e-7


def _kill_once(marker: str, prefix: str):
    """A worker plugin that kills its own worker process at the first task of one kind."""
    from distributed import WorkerPlugin

    class KillOnce(WorkerPlugin):
        def __init__(self) -> None:
            self.marker, self.prefix = marker, prefix

        def transition(self, key, start, finish, **kwargs):  # noqa: D102
            name = key if isinstance(key, str) else str(key)
            if finish == "executing" and self.prefix in name and not os.path.exists(self.marker):
                Path(self.marker).write_text("killed")
                os._exit(1)

    return KillOnce()


def test_worker_killed_mid_pass_reruns_the_task(tmp_path, rng, client):
    import cloudpickle

    from ttcore.scale.codec import compress_store

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    a = _tt_tensor(rng)
    st = _store(tmp_path, a)
    ref = compress_store(st, "tt", 0.01, engine=LocalEngine(1))
    marker = tmp_path / "killed"
    client.register_plugin(_kill_once(str(marker), "tt_gram_pair"), name="kill-once")
    out = tmp_path / "out"
    out.mkdir()
    try:
        c = compress_store(st, "tt", 0.01, client=client)
        ttcore.format.save(out / "a.ttbtf", c)
    finally:
        client.unregister_worker_plugin("kill-once")
    assert marker.read_text() == "killed"  # the fault really happened, mid-pass
    assert c.ranks == ref.ranks
    assert abs(c.metrics["relative_error"] - ref.metrics["relative_error"]) <= 1e-9
    assert sorted(p.name for p in out.iterdir()) == ["a.ttbtf"]  # no partial or temp output
    client.wait_for_workers(2, timeout=60)


def _set_blas_threads(n: int) -> set[int]:
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=n, user_api="blas")  # not restored: the worker keeps n
    return _blas_threads()


def test_dask_tasks_run_on_one_blas_thread(client):
    """Inside a dask worker whose BLAS has 2 threads (forced, from another thread of the
    worker than the tasks': the nanny gives its workers 1, a worker started otherwise has
    one per core), every task sees 1."""
    import cloudpickle

    from ttcore.scale import DaskEngine

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        before = client.run(_set_blas_threads, 2)
        assert {frozenset(v) for v in before.values()} == {frozenset({2})}
        seen: dict[int, set[int]] = {}
        DaskEngine(client).run(_blas_threads, [()] * 4, seen.__setitem__)
        assert seen == {i: {1} for i in range(4)}
    finally:
        client.run(_set_blas_threads, 1)


# ---- batch ---------------------------------------------------------------------------------


def _inputs(tmp_path: Path, rng: np.random.Generator, n: int = 3) -> list[str]:
    out = []
    for i in range(n):
        a = (rng.random((6, 6, 3, 5, 5)) * 255).astype(np.uint8)
        st = zarrstore.write_store(tmp_path / f"m{i}.zarr", a.shape, a.dtype,
                                   lambda t, a=a: a[t.x0:t.x1, t.y0:t.y1], views=_dirs(5),
                                   lights=_dirs(5), tile=3)
        out.append(str(st.path))
    return out


def test_batch_resumes_without_redoing_finished_outputs(tmp_path, rng, monkeypatch):
    inputs = _inputs(tmp_path, rng)
    out = tmp_path / "out"
    jobs = batch_mod.make_jobs(inputs, out, ["tt"], [0.2])
    real = batch_mod.run_job
    calls: list[str] = []

    def interrupted(job):
        calls.append(job.input)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the user stops the batch during its second job
        return real(job)

    monkeypatch.setattr(batch_mod, "run_job", interrupted)
    with pytest.raises(KeyboardInterrupt):
        batch_mod.run_batch(jobs, LocalEngine(1))
    assert sorted(p.name for p in out.iterdir()) == [Path(jobs[0].output).name]
    first = Path(jobs[0].output).stat().st_mtime_ns

    calls.clear()
    monkeypatch.setattr(batch_mod, "run_job", lambda job: (calls.append(job.input), real(job))[1])
    rows = batch_mod.run_batch(jobs, LocalEngine(1))
    assert calls == inputs[1:]
    assert [r["status"] for r in rows] == ["skipped", "done", "done"]
    assert Path(jobs[0].output).stat().st_mtime_ns == first
    jpath, cpath = batch_mod.write_summary(rows, out)
    table = json.loads(jpath.read_text())["jobs"]
    assert [r["status"] for r in table] == ["skipped", "done", "done"]
    assert cpath.read_text().splitlines()[0].startswith("input,method,eps")


def test_batch_on_the_cluster(tmp_path, rng, client):
    from ttcore.scale import DaskEngine

    inputs = _inputs(tmp_path, rng, 2)
    jobs = batch_mod.make_jobs(inputs, tmp_path / "out", ["tt", "tucker"], [0.2])
    rows = batch_mod.run_batch(jobs, DaskEngine(client))
    assert [r["status"] for r in rows] == ["done"] * 4
    local = batch_mod.run_batch(batch_mod.make_jobs(inputs, tmp_path / "o2", ["tt", "tucker"],
                                                    [0.2]), LocalEngine(1))
    for r1, r2 in zip(rows, local, strict=True):
        assert r1["result_ranks"] == r2["result_ranks"]
        assert abs(r1["relative_error"] - r2["relative_error"]) <= 1e-9


# ---- the registry's hook: which methods stream, and how ---------------------------------


def test_a_method_streams_through_what_it_registered(tmp_path, rng, monkeypatch):
    """compress_store takes a method's streamed version from ttcore.methods (no method named
    in ttcore.scale): one without is refused naming those with one; one that registers a
    Streamed is run through it, with only the options it declares, its settings recorded."""
    from ttcore import methods
    from ttcore.scale.codec import compress_store

    assert methods.streamed_names() == ("tt", "tucker")
    assert methods.get("tt").streamed is methods.streamed("tt")
    assert methods.get("pca").streamed is None and methods.streamed("nonesuch") is None
    st = _store(tmp_path, _tt_tensor(rng))
    with pytest.raises(ValueError, match="with tt or tucker; got method 'pca'"):
        compress_store(st, "pca", 0.05, engine=LocalEngine(1))

    seen: dict = {}

    def compress(store, *, eps, ranks, order, progress, memory, engine, **options):
        seen.update(options, eps=eps, ranks=ranks, order=order)
        dec, _ = methods.get("pca").compress(np.asarray(store.to_btf().data), eps=eps,
                                             ranks=ranks, order=order, progress=None)
        return dec, {"components": dec.ranks, "by": "the test's hook"}

    monkeypatch.setitem(methods._STREAMED, "pca",
                        methods.Streamed(plan=lambda *a, **k: None, compress=compress,
                                         options=("iters",)))
    assert methods.streamed_names() == ("tt", "tucker", "pca")
    c = compress_store(st, "pca", 0.05, engine=LocalEngine(1), iters=7, budget="fixed")
    assert seen == {"iters": 7, "eps": 0.05, "ranks": None, "order": (0, 1, 2, 3, 4)}
    assert c.method == "pca" and c.settings["by"] == "the test's hook"
    assert c.settings["streamed"] is True and c.metrics["relative_error"] <= 0.05 + 1e-6
