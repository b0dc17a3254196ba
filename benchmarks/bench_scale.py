"""Beyond memory and one machine (issue 19): streamed TT-SVD of chunked stores, dask, batches.

Three parts, each measured in fresh subprocesses so the peak resident memory the OS
reports (``ru_maxrss`` of the child and its reaped children) belongs to one contender:

``big``
    A 400 x 400 x 3 x 151 x 151 uint8 BTF (1.09e10 values, the size of a UBO2014
    material) written chunk by chunk into a zarr store by a cheap structured
    generator (:func:`generate`), then ``ttbtf compress STORE --eps 0.05 --memory 6GB``:
    time, peak RSS, exact error, ranks and the stated plan.
``quarter``
    The same generator at 200 x 200 (a quarter: 2.7e9 values), TT-SVD at eps 0.05 three
    ways in one run: in-core (the store read into memory, :func:`ttcore.tt_svd`; once with
    the machine's BLAS threads and once with BLAS held to one thread), streamed from the
    store in this process, and on a LocalCluster of 2 worker processes; first a probe of
    one ``ssyrk`` on 1 and 2 BLAS threads (:func:`blas_probe`), the in-core's main cost.
``batch``
    ``ttbtf batch`` over the six synthetic materials at 128 x 128 (TT, eps 0.05) on a
    LocalCluster(2), against the same jobs one after another in one process: wall times
    and their ratio. The materials are generated (cached) before either is timed.

The generator: ``A = sqrt(sum_k w_k s_k(x, y, c) a_k(v, l))`` scaled to 8 bits, with 24
terms of decaying weight, smooth random spatial fields in random colours and smooth
angular lobes ``(n_k . l)+ (m_k . v)+^p_k`` over 151 directions up to 75 degrees
(a Fibonacci spiral). The square root makes it only approximately low rank; a per-texel
albedo variation of 8 % (a hash of the texel, so any tiling writes the same values) gives
the texel modes some rank. It is far more compressible than a measured material.

Usage (``big`` writes about 11 GB of raw values; check ``df`` first)::

    flock /work/heavy.lock .venv/bin/python benchmarks/bench_scale.py big --dir DIR
    flock /work/heavy.lock .venv/bin/python benchmarks/bench_scale.py quarter --dir DIR
    flock /work/heavy.lock .venv/bin/python benchmarks/bench_scale.py batch --dir DIR
    flock /work/heavy.lock .venv/bin/python benchmarks/bench_scale.py model --dir DIR

``quarter --only-store``, ``model --only-store`` and ``batch --only-store`` (the six
materials into the cache) write the inputs and stop, so that
generating and timing can be jobs of their own; ``model --tiles 8`` measures only some
points (the others are kept in ``DIR/model-points.json`` and not measured again).

``model``
    Time of the streamed TT-SVD of a 96 x 96 store against the tile size (8, 16, 32) and
    the engine (1 or 2 threads in process, LocalCluster of 1 or 2 workers), and a
    least-squares fit ``T = t0 + (t_chunk chunks + t_value values) / min(workers, cores)``
    (docs/SCALE.md), with every point's residual and CPU time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from _scale_model import fit_model, fit_own_cores, model_table, own_cores_table  # noqa: E402

K_TERMS = 24


def directions151() -> Any:
    """151 directions on a Fibonacci spiral over the cap theta <= 75 degrees."""
    from ttcore.btf import Directions

    n = 151
    i = np.arange(n) + 0.5
    cos_max = math.cos(math.radians(75.0))
    theta = np.degrees(np.arccos(1.0 - i / n * (1.0 - cos_max)))
    phi = np.degrees(i * math.pi * (3.0 - math.sqrt(5.0))) % 360.0
    return Directions(theta, phi)


def _factors(size: int, seed: int = 19) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """(angular (K, V*L), per-term spatial parameters, colours (K, 3)) of the generator."""
    rng = np.random.default_rng(seed)
    d = directions151().vectors
    ang = np.empty((K_TERMS, len(d) * len(d)), dtype=np.float32)
    for k in range(K_TERMS):
        n_k = rng.normal(size=3) + [0, 0, 2.5]
        m_k = rng.normal(size=3) + [0, 0, 2.5]
        n_k /= np.linalg.norm(n_k)
        m_k /= np.linalg.norm(m_k)
        p = rng.uniform(1.0, 8.0)
        lv = np.clip(d @ m_k, 0, None) ** p  # view lobe
        ll = np.clip(d @ n_k, 0, None)  # light: cosine
        ang[k] = np.outer(lv, ll).reshape(-1) * (k + 1.0) ** -0.3
    waves = [rng.uniform(-1, 1, size=(4, 4)) * [[24 / 400, 24 / 400, 2 * math.pi, 1.0]]
             for _ in range(K_TERMS)]
    colours = rng.uniform(0.2, 1.0, size=(K_TERMS, 3))
    return ang, waves, colours


def _values(x0: int, x1: int, y0: int, y1: int, ang: np.ndarray, waves: list[np.ndarray],
            colours: np.ndarray) -> np.ndarray:
    """The generator's values (before the 8-bit scaling) of one tile, ``(texels * 3, V * L)``."""
    xs, ys = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1), indexing="ij")
    spatial = np.empty((x1 - x0, y1 - y0, 3, K_TERMS), dtype=np.float32)
    for k, w in enumerate(waves):
        f = 1.2 + sum(a * np.sin(2 * math.pi * (fx * xs + fy * ys) + ph)
                      for fx, fy, ph, a in w)
        spatial[..., k] = f[..., None] * colours[k]
    # per-texel albedo variation (8 %), from a hash of the texel: any tiling gives the same
    h = (xs * 73856093 ^ ys * 19349663) % 1000003
    noise = 1.0 + 0.08 * (np.sin(h.astype(np.float64) * 12.9898) * 43758.5453 % 1.0 - 0.5) * 2
    spatial *= noise[..., None, None].astype(np.float32)
    vals = spatial.reshape(-1, K_TERMS) @ ang
    return np.sqrt(np.clip(vals, 0, None), out=vals)


def _tile(x0: int, x1: int, y0: int, y1: int, ang: np.ndarray, waves: list[np.ndarray],
          colours: np.ndarray, peak: float) -> np.ndarray:
    vals = _values(x0, x1, y0, y1, ang, waves, colours)
    vals *= 255.0 / peak
    return np.clip(vals, 0, 255).astype(np.uint8).reshape(x1 - x0, y1 - y0, 3, 151, 151)


def generate(path: Path, size: int, tile: int = 16) -> Any:
    """Write the generator's ``size x size x 3 x 151 x 151`` uint8 BTF as a store."""
    from ttcore.btf import zarrstore

    ang, waves, colours = _factors(size)
    # the peak from a sparse sample of texels (values above it clip at 255)
    probe = _values(0, size, 0, 1, ang, waves, colours)
    peak = float(np.percentile(probe, 99.9) * 1.05) or 1.0
    d = directions151()
    t0 = time.perf_counter()
    st = zarrstore.write_store(
        path, (size, size, 3, 151, 151), np.uint8,
        lambda t: _tile(t.x0, t.x1, t.y0, t.y1, ang, waves, colours, peak),
        views=d, lights=d, name=f"scale-generator-{size}",
        provenance={"generator": "benchmarks/bench_scale.py", "terms": K_TERMS, "seed": 19},
        tile=tile)
    return st, time.perf_counter() - t0


def _measured(cmd: list[str], timeout: float) -> dict[str, Any]:
    """Run ``cmd`` in a fresh wrapper process: wall time, exit code, peak RSS of the child
    and the CPU time (user + system) of the child and its reaped children (dask workers).
    A child still running after ``timeout`` seconds is killed (exit code ``"timeout"``)."""
    wrapper = "\n".join([
        "import json, resource, subprocess, sys, time",
        "t = time.perf_counter()",
        "try:",
        "    r = subprocess.run(sys.argv[2:], capture_output=True, text=True,"
        " timeout=float(sys.argv[1]))",
        "    rc, o, e = r.returncode, r.stdout, r.stderr",
        "except subprocess.TimeoutExpired as x:",
        "    rc, o, e = 'timeout', '', f'stopped after {x.timeout:.0f} s'",
        "u = resource.getrusage(resource.RUSAGE_CHILDREN)",
        "print(json.dumps({'rc': rc, 'wall_s': time.perf_counter() - t,"
        " 'peak_rss_bytes': u.ru_maxrss * 1024, 'cpu_s': u.ru_utime + u.ru_stime,"
        " 'stdout': o, 'stderr': e[-4000:]}))"])
    out = subprocess.run([sys.executable, "-c", wrapper, str(timeout), *cmd],
                         capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout)


def _gb(n: float) -> str:
    return f"{n / 1e9:.2f} GB"


def _store(path: Path, size: int) -> tuple[Any, float | None]:
    """The store at ``path``, generated at ``size`` texels a side if it is not there yet
    (then with the seconds generating took)."""
    from ttcore.btf import zarrstore

    if zarrstore.is_store(path):
        return zarrstore.open_store(path), None
    return generate(path, size)


def part_big(args: argparse.Namespace) -> dict[str, Any]:
    path = Path(args.dir) / "big.zarr"
    st, t_gen = _store(path, 400)
    disk = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    out = Path(args.dir) / "big.ttbtf"
    res = _measured([sys.executable, "-m", "ttbtf_app", "compress", str(path), "-o", str(out),
                     "--eps", "0.05", "--memory", args.memory, "--json", "-q"], args.timeout)
    obj = json.loads(res["stdout"]) if res["rc"] == 0 else {}
    return {"shape": list(st.shape), "values": math.prod(st.shape), "raw_bytes": st.nbytes,
            "disk_bytes": disk, "t_generate_s": t_gen, "memory": args.memory,
            "rc": res["rc"], "wall_s": res["wall_s"], "peak_rss_bytes": res["peak_rss_bytes"],
            "relative_error": obj.get("relative_error"), "psnr": obj.get("psnr"),
            "ranks": obj.get("ranks"), "nbytes": obj.get("nbytes"),
            "compression_ratio": obj.get("compression_ratio"),
            "t_decompose_s": obj.get("t_decompose_s"), "plan": obj.get("plan"),
            "stderr": res["stderr"] if res["rc"] else ""}


#: The quarter's contenders; the second holds BLAS to one thread (on a loaded 2-core machine
#: OpenBLAS's own two threads wait for each other: measured 17x slower on a Gram block).
VARIANTS = ("in-core", "in-core (BLAS 1 thread)", "streamed", "LocalCluster(2)")
IN_CORE_BLAS1 = VARIANTS[1]


def variant(name: str, store: str, memory: str, max_rank: int) -> dict[str, Any]:
    """One contender of the quarter-size job (run in its own process)."""
    import warnings

    import ttcore
    from ttcore.btf import zarrstore
    from ttcore.scale import tt_svd_store

    warnings.simplefilter("ignore")
    st = zarrstore.open_store(store)
    t0 = time.perf_counter()
    extra: dict[str, Any] = {}
    if name.startswith("in-core"):
        import contextlib

        from threadpoolctl import threadpool_limits

        data = st.to_btf().data
        t_read = time.perf_counter() - t0
        t1 = time.perf_counter()
        # right to left, as the streamed TT-SVD runs (auto could pick the other sweep,
        # whose ranks may differ slightly)
        with (threadpool_limits(1, user_api="blas") if name == IN_CORE_BLAS1
              else contextlib.nullcontext()):
            tt = ttcore.tt_svd(data, 0.05, max_rank=max_rank, sweep="right")
        extra = {"t_read_s": t_read, "t_tt_s": time.perf_counter() - t1}
    elif name == "streamed":
        tt = tt_svd_store(st, 0.05, max_rank=max_rank, memory=memory)
    else:
        from distributed import Client, LocalCluster

        t_up = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            extra = {"t_cluster_start_s": time.perf_counter() - t_up}
            t0 = time.perf_counter()
            tt = tt_svd_store(st, 0.05, max_rank=max_rank, memory=memory, client=client)
    return {"variant": name, "seconds": time.perf_counter() - t0, "ranks": list(tt.ranks),
            "error": tt.error, "methods": list(tt.methods), **extra}


def blas_probe(rows: int = 336_000, repeat: int = 5) -> dict[str, Any]:
    """``ssyrk`` of a ``(rows, 151)`` float32 block (the in-core TT-SVD's last-mode Gram, in
    pieces like its own) on 1 and on 2 OpenBLAS threads, twice each, alternating: mean wall
    and CPU time per call. On a loaded machine two threads spin waiting for each other, which
    shows as CPU time far above one thread's for the same product."""
    import scipy.linalg as sl
    from threadpoolctl import threadpool_limits

    a = np.asfortranarray(np.random.default_rng(0).random((rows, 151), dtype=np.float32).T)
    out: dict[str, Any] = {"rows": rows, "load_before": os.getloadavg()[0]}
    for n in (1, 2, 1, 2):
        with threadpool_limits(n, user_api="blas"):
            sl.blas.ssyrk(1.0, a)
            t, c = time.perf_counter(), time.process_time()
            for _ in range(repeat):
                sl.blas.ssyrk(1.0, a)
            out.setdefault(f"threads_{n}", []).append(
                {"wall_s": (time.perf_counter() - t) / repeat,
                 "cpu_s": (time.process_time() - c) / repeat})
    out["load_after"] = os.getloadavg()[0]
    return out


def part_quarter(args: argparse.Namespace) -> dict[str, Any]:
    from ttcore.scale.budget import parse_size

    path = Path(args.dir) / "quarter.zarr"
    st, t_gen = _store(path, 200)
    if args.only_store:
        return {"store": str(path), "shape": list(st.shape), "t_generate_s": t_gen}
    probe = blas_probe()
    rows = []
    for name in args.variants.split(",") if args.variants else VARIANTS:
        load = os.getloadavg()[0]
        res = _measured([sys.executable, str(Path(__file__)), "variant", "--name", name,
                         "--store", str(path), "--memory", args.memory,
                         "--max-rank", str(args.max_rank)], args.timeout)
        row = json.loads(res["stdout"].strip().splitlines()[-1]) if res["rc"] == 0 else {
            "variant": name, "failed": res["stderr"]}
        row.update(wall_s=res["wall_s"], peak_rss_bytes=res["peak_rss_bytes"], cpu_s=res["cpu_s"],
                   load_before=load, load_after=os.getloadavg()[0])
        rows.append(row)
    budget = parse_size(args.memory)
    return {"shape": list(st.shape), "raw_bytes": st.nbytes, "t_generate_s": t_gen,
            "max_rank": args.max_rank, "memory": args.memory, "blas_probe": probe, "rows": rows,
            **compare(rows, budget)}


def compare(rows: list[dict[str, Any]], budget: int, tol: float = 1e-6) -> dict[str, Any]:
    """Whether the contenders agree (all ran, same ranks, errors within ``tol``) and whether
    every streamed one stayed within ``budget`` bytes of peak RSS."""
    ok = [r for r in rows if "error" in r]
    same_ranks = len(ok) == len(rows) and len({tuple(r["ranks"]) for r in ok}) == 1
    diff = max((abs(r["error"] - ok[0]["error"]) for r in ok), default=math.inf)
    streamed = [r for r in rows if not str(r.get("variant")).startswith("in-core")]
    return {"all_ran": len(ok) == len(rows), "same_ranks": same_ranks,
            "max_error_difference": diff, "equal": same_ranks and diff <= tol,
            "streamed_within_budget": bool(streamed) and all(
                r.get("peak_rss_bytes", math.inf) <= budget for r in streamed)}


def part_batch(args: argparse.Namespace) -> dict[str, Any]:
    """``ttbtf batch --workers 2`` against the same jobs one after another in one process,
    once with the machine's BLAS threads and once with BLAS held to one thread (on a loaded
    machine OpenBLAS's own threads wait for each other, which alone can decide the ratio)."""
    import ttcore.btf as tb
    from ttcore.btf.synthetic import GENERATOR_VERSION

    names = tb.materials()
    t0 = time.perf_counter()
    for n in names:  # generated once into the cache, so no contender pays for it
        tb.synthetic(n, size=args.batch_size)
    t_gen = time.perf_counter() - t0
    head = {"materials": names, "size": args.batch_size, "generator_version": GENERATOR_VERSION,
            "cache": os.environ.get("TTBTF_CACHE_DIR"), "t_generate_s": t_gen}
    if args.only_store:
        return head
    runs: dict[str, dict[str, Any]] = {}
    seq = [(label, blas) for label, blas in (("sequential", "default"), ("sequential_blas1", "1"))
           if label in args.sequential.split(",")]
    for label, blas in seq:
        d = Path(args.dir) / f"batch-{label}"
        _empty(d)
        res = _measured([sys.executable, str(Path(__file__)), "sequential", "--out", str(d),
                         "--batch-size", str(args.batch_size), "--blas", blas], args.timeout)
        obj = json.loads(res["stdout"].strip().splitlines()[-1]) if res["rc"] == 0 else {
            "stderr": res["stderr"]}
        runs[label] = {"rc": res["rc"], "wall_s": res["wall_s"], "cpu_s": res["cpu_s"],
                       "peak_rss_bytes": res["peak_rss_bytes"], **obj}
    d = Path(args.dir) / "batch"
    _empty(d)
    res = _measured([sys.executable, "-m", "ttbtf_app", "batch", *names, "--size",
                     str(args.batch_size), "-o", str(d), "--eps", "0.05", "--workers", "2",
                     "--json", "-q"], args.timeout)
    obj = json.loads(res["stdout"]) if res["rc"] == 0 else {"stderr": res["stderr"]}
    runs["batch_workers2"] = {"rc": res["rc"], "wall_s": res["wall_s"], "cpu_s": res["cpu_s"],
                              "peak_rss_bytes": res["peak_rss_bytes"],
                              "engine": obj.get("engine"), "rows": [_job_row(r) for r in
                                                                    obj.get("jobs", [])]}
    rows = {k: v.get("rows", []) for k, v in runs.items()}
    ref = rows[seq[0][0]] if seq else rows["batch_workers2"]
    same = all(len(r) == len(names) and all(x["status"] == "done" for x in r)
               for r in rows.values()) and all(
        [x["result_ranks"] for x in r] == [x["result_ranks"] for x in ref]
        for r in rows.values())
    diff = max((abs(a["relative_error"] - b["relative_error"]) for r in rows.values()
                for a, b in zip(r, ref, strict=False)), default=math.inf)
    bw = runs["batch_workers2"]["wall_s"]
    return {**head, "runs": runs, "same_ranks": same, "max_error_difference": diff,
            # a ratio only between contenders that both finished
            **{f"ratio_{label}_over_batch": runs[label]["wall_s"] / bw for label, _ in seq
               if runs[label]["rc"] == 0 and runs["batch_workers2"]["rc"] == 0}}


def _empty(d: Path) -> None:
    if d.exists():
        for f in d.iterdir():
            f.unlink()


def _job_row(r: dict[str, Any]) -> dict[str, Any]:
    return {k: r.get(k) for k in ("input", "status", "result_ranks", "relative_error",
                                  "seconds")}


def sequential(out: str, size: int, blas: str) -> dict[str, Any]:
    """The six jobs one after another in this process (no dask); ``blas`` ``"1"`` holds
    BLAS to one thread."""
    import contextlib

    import ttcore.btf as tb
    from ttcore.scale import LocalEngine
    from ttcore.scale.batch import make_jobs, run_batch

    jobs = make_jobs(tb.materials(), out, ["tt"], [0.05], size=size)
    if blas == "1":
        from threadpoolctl import threadpool_limits
        ctx: Any = threadpool_limits(1, user_api="blas")
    else:
        ctx = contextlib.nullcontext()
    t0 = time.perf_counter()
    with ctx:
        rows = run_batch(jobs, LocalEngine(1))
    return {"jobs_s": time.perf_counter() - t0, "blas": blas,
            "rows": [_job_row(r) for r in rows]}


def _timed_task(fn: Any, *args: Any, **kwargs: Any) -> tuple[Any, float, float]:
    """``fn``'s result, the CPU time of the thread that ran it and of its whole process
    meanwhile (in a one-thread dask worker: the task with zarr's decoding threads)."""
    t, c = time.thread_time(), time.process_time()
    res = fn(*args, **kwargs)
    return res, time.thread_time() - t, time.process_time() - c


def timed_engine(inner: Any) -> Any:
    """``inner`` (an engine) that also records the CPU time of every task it runs."""
    from ttcore.scale import Engine

    class Timed(Engine):
        def __init__(self) -> None:
            self.workers, self.distributed = inner.workers, inner.distributed
            self.tasks_per_worker = inner.tasks_per_worker
            self.task_cpu: list[float] = []
            self.task_process_cpu: list[float] = []

        def run(self, fn, args, on_result, progress=None, label="pass", shared=None):  # type: ignore[no-untyped-def]
            def put(i: int, res: tuple[Any, float, float]) -> None:
                self.task_cpu.append(res[1])
                self.task_process_cpu.append(res[2])
                on_result(i, res[0])

            inner.run(_timed_task, [(fn, *a) for a in args], put, progress, label, shared)

        def close(self) -> None:
            inner.close()

        def describe(self) -> str:
            return inner.describe()

    return Timed()


def timing(store: str, engine: str, workers: int) -> dict[str, Any]:
    """One point of the time model: the streamed TT-SVD of ``store`` on one engine.

    Besides the wall time, CPU times that the machine's load hardly moves: ``work_cpu_s``,
    what the workers share (the tasks, with the threads zarr decodes chunks on), and
    ``serial_cpu_s``, the driver's main thread outside the tasks (eigendecompositions,
    sums, the in-core tail: what no worker takes over). In this process the work is the
    process's CPU time less the serial part; on dask, the workers' process CPU time during
    each task (one thread per worker, so one task at a time).
    """
    import warnings

    from ttcore.btf import zarrstore
    from ttcore.scale import LocalEngine, tt_svd_store
    from ttcore.scale.engine import DaskEngine

    warnings.simplefilter("ignore")
    st = zarrstore.open_store(store)
    extra: dict[str, Any] = {}
    if engine == "local":
        eng = timed_engine(LocalEngine(workers))
        t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        tt = tt_svd_store(st, 0.05, engine=eng)
    else:
        from distributed import Client, LocalCluster

        t_up = time.perf_counter()
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            extra["t_cluster_start_s"] = time.perf_counter() - t_up
            client.run(lambda: __import__("ttcore.scale"))  # imports, not counted
            eng = timed_engine(DaskEngine(client))
            t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
            tt = tt_svd_store(st, 0.05, engine=eng)
    seconds, cpu, main = (time.perf_counter() - t0, time.process_time() - c0,
                          time.thread_time() - m0)
    task_cpu = float(sum(eng.task_cpu))
    if engine == "local":
        # LocalEngine(1) runs its tasks on the calling thread, LocalEngine(2) on a pool's
        serial = main - (task_cpu if workers == 1 else 0.0)
        work = cpu - serial
    else:
        serial, work = main, float(sum(eng.task_process_cpu))
    return {"engine": engine, "workers": workers, "tile": list(st.tile_shape),
            "chunks": len(st.tiles()), "seconds": seconds, "tasks": len(eng.task_cpu),
            "task_cpu_s": task_cpu, "work_cpu_s": work, "serial_cpu_s": serial,
            "driver_cpu_s": cpu,
            "ranks": list(tt.ranks), "error": tt.error, **extra}


ENGINES = (("local", 1), ("local", 2), ("dask", 1), ("dask", 2))


def part_model(args: argparse.Namespace) -> dict[str, Any]:
    """Streamed TT-SVD time against workers and chunk size, and a least-squares model.

    ``T = t0 + (t_chunk * chunks + t_value * values) / min(workers, cores)``: a fixed
    part (eigendecompositions, the in-core tail, task start-up), a per-chunk overhead
    (one read, one decompression, small BLAS calls) and the streamed arithmetic, both
    shared by the workers. Every measured point is kept in ``DIR/model-points.json``, so the
    part can run in steps (``--tiles 8``, then ``--tiles 16,32``) and a point already
    measured is not measured again; the fit uses all points there.
    """
    from ttcore.btf import zarrstore

    size = args.model_size
    src = Path(args.dir) / f"model-{size}-16.zarr"
    if not zarrstore.is_store(src):
        generate(src, size, 16)
    tiles = [int(t) for t in args.tiles.split(",")]
    for tile in tiles:
        path = Path(args.dir) / f"model-{size}-{tile}.zarr"
        if not zarrstore.is_store(path):
            base = zarrstore.open_store(src)
            zarrstore.write_store(path, base.shape, base.dtype,
                                  lambda t, b=base: np.asarray(b.array[t.key]),
                                  views=base.views, lights=base.lights, tile=tile)
    if args.only_store:
        return {"stores": [str(Path(args.dir) / f"model-{size}-{t}.zarr") for t in tiles]}
    saved = Path(args.dir) / "model-points.json"
    points = json.loads(saved.read_text()) if saved.exists() else []
    for tile in tiles:
        path = Path(args.dir) / f"model-{size}-{tile}.zarr"
        for engine, workers in ENGINES:
            if any(p.get("size") == size and p.get("tile_arg") == tile
                   and p.get("engine") == engine and p.get("workers") == workers
                   and "work_cpu_s" in p for p in points):
                continue
            load = os.getloadavg()[0]
            res = _measured([sys.executable, str(Path(__file__)), "timing", "--store",
                             str(path), "--name", engine, "--workers", str(workers)],
                            args.timeout)
            row = json.loads(res["stdout"].strip().splitlines()[-1]) if res["rc"] == 0 else {
                "engine": engine, "workers": workers, "failed": res["stderr"]}
            row.update(size=size, tile_arg=tile, peak_rss_bytes=res["peak_rss_bytes"],
                       cpu_s=res.get("cpu_s"), wall_s=res["wall_s"], load_before=load,
                       load_after=os.getloadavg()[0])
            points = [p for p in points if not (p.get("size") == size and p.get("tile_arg")
                                                == tile and p.get("engine") == engine
                                                and p.get("workers") == workers)] + [row]
            saved.write_text(json.dumps(points, indent=1))
    values = float(math.prod(zarrstore.open_store(src).shape))
    mine = [p for p in points if p.get("size") == size]
    fit = fit_model(mine, values, os.cpu_count() or 1)
    own = fit_own_cores(mine, values, os.cpu_count() or 1)
    print(model_table(fit), file=sys.stderr)
    print(own_cores_table(own), file=sys.stderr)
    return {"shape": list(zarrstore.open_store(src).shape), "points": points, "fit": fit,
            "fit_own_cores": own}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("part", choices=("big", "quarter", "batch", "model", "variant", "sequential",
                                    "timing"))
    p.add_argument("--dir", default="/work/scale-bench", help="where the stores go")
    p.add_argument("--memory", default="6GB", help="budget of the streamed jobs")
    p.add_argument("--max-rank", type=int, default=2000,
                   help="rank cap of the quarter job (the in-core planner's worst case "
                   "otherwise assumes rank 22801 for the first projection)")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--model-size", type=int, default=96, help="texels a side, model part")
    p.add_argument("--tiles", default="4,8,16,24",
                   help="tile sizes of the model part (at 96: 576, 144, 36, 16 chunks, each a "
                   "multiple of the 2 x workers tasks, so no worker waits for another)")
    p.add_argument("--only-store", action="store_true",
                   help="quarter/model/batch: write the part's inputs and stop (a job of its own)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--blas", default="default", choices=("default", "1"),
                   help="sequential: BLAS threads")
    p.add_argument("--sequential", default="sequential,sequential_blas1",
                   help="batch: the one-process contenders to run (sequential: the machine's "
                   "BLAS threads; sequential_blas1: BLAS on one thread)")
    p.add_argument("--variants", default="",
                   help="quarter: the contenders to run, comma-separated (default: all of "
                   + ", ".join(VARIANTS) + ")")
    p.add_argument("--timeout", type=float, default=7200, help="seconds per contender")
    p.add_argument("--name"), p.add_argument("--store"), p.add_argument("--out")
    args = p.parse_args(argv)
    if args.part == "variant":
        print(json.dumps(variant(args.name, args.store, args.memory, args.max_rank)))
        return 0
    if args.part == "timing":
        print(json.dumps(timing(args.store, args.name, args.workers)))
        return 0
    if args.part == "sequential":
        print(json.dumps(sequential(args.out, args.batch_size, args.blas)))
        return 0
    Path(args.dir).mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    t0 = time.perf_counter()
    parts = {"big": part_big, "quarter": part_quarter, "batch": part_batch, "model": part_model}
    result = parts[args.part](args)
    result.update(part=args.part, load_before=load, load_after=os.getloadavg(),
                  total_s=time.perf_counter() - t0, cpus=os.cpu_count(),
                  maxrss_self=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    print(json.dumps(result, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
