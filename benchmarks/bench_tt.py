"""Benchmark of the TT engine against its peers, in one run (issues 2 and 21).

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_tt.py            # 64 x 64 x 3 x 81 x 81, eps 0.03
    PYTHONPATH=. python benchmarks/bench_tt.py --size 32 --skip-peers   # quick look
    PYTHONPATH=. python benchmarks/bench_tt.py --threads 2              # BLAS threads

The peers run in their own interpreter (``--peer-python``, default the venv
``/work/peers/tt-peers`` when it exists, else this one with the ``bench`` extra);
make that venv with ``python3 -m venv /work/peers/tt-peers &&
/work/peers/tt-peers/bin/pip install numpy scipy tensorly teneva``.

Compares, on a realistic synthetic BTF (``ttcore.btf.synthetic``, corduroy by
default):

- ``ttcore.tt_svd`` (from the uint8 array) against
  ``tensorly.decomposition.tensor_train`` and teneva's TT-SVD (``_peers.py``),
  both given the float32 array and the ranks ttcore chose, in the axis order that makes
  their left-to-right sweep ttcore's (reversed after a right-to-left sweep; tensorly also
  once on the array as it is): wall time, relative error (measured here on each one's
  dense decode), peak resident memory;
- ``TensorTrain.fibers`` (1000 random texels, 3 colours each) against
  ``teneva.get_many`` on the same cores (3000 multi-indices);
- one full 64 x 64 RGB slice ``slice({3: v, 4: l})``.

A machine probe (``_probe.py``: sgemm/dgemm GFLOP/s, memory GB/s) opens the run.
Peak memory of ttcore is the resident set size sampled every 2 ms during the call,
minus the size before it (the sampler thread's CPU time is taken off ttcore's); a peer's is
its process's ``ru_maxrss``. Times drift on a
shared machine; the ratios in one run are what to compare.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _threads_from_argv(argv: list[str]) -> str:
    """``--threads N`` must act before numpy loads OpenBLAS, so it is read here."""
    for i, arg in enumerate(argv):
        if arg == "--threads" and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith("--threads="):
            return arg.split("=", 1)[1]
    return os.environ.get("OPENBLAS_NUM_THREADS", "1")


# One BLAS thread by default, for every contender alike: on this shared 2-core machine
# (load average ~10) two OpenBLAS threads made the same tt_svd 10x slower (148 s vs 15 s).
_THREADS = _threads_from_argv(sys.argv[1:])
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = _THREADS

import numpy as np  # noqa: E402
import psutil  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _probe import probe  # noqa: E402

import ttcore.btf  # noqa: E402
from ttcore import TensorTrain, tt_svd  # noqa: E402
from ttcore.metrics import psnr_from_relative_error, relative_error  # noqa: E402

PEERS_VENV = Path("/work/peers/tt-peers/bin/python")


class PeakRSS:
    """Context manager sampling the process RSS in a thread; ``peak`` = max increase (bytes)."""

    def __init__(self, interval: float = 0.002) -> None:
        self.proc = psutil.Process()
        self.interval = interval
        self.peak = 0
        self.cpu = 0.0
        self._stop = threading.Event()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss - self.base)
            time.sleep(self.interval)
        self.cpu = time.thread_time()  # the sampler's own CPU time, for the caller to subtract

    def __enter__(self) -> PeakRSS:
        gc.collect()
        self.base = self.proc.memory_info().rss
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.peak = max(self.peak, self.proc.memory_info().rss - self.base)
        self._stop.set()
        self._thread.join()


def timed(fn: Callable[[], Any], repeat: int = 1) -> tuple[float, Any]:
    """Median wall time (s) of ``repeat`` calls and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def fresh(tt: TensorTrain) -> TensorTrain:
    """The same TT without any decoding cache (for cold timings)."""
    meta, arrays = tt.to_arrays()
    return TensorTrain.from_arrays(meta, arrays)


def run_peer(python: str, job: str, src: Path, ranks: tuple[int, ...] = ()
             ) -> tuple[dict[str, Any], Any]:
    """Run one ``_peers.py`` job in ``python``; its JSON line and its ``.npz`` output."""
    dst = src.with_name(f"{job}.npz")
    cmd = [python, str(Path(__file__).with_name("_peers.py")), job, str(src), str(dst)]
    if ranks:
        cmd.append(",".join(map(str, ranks)))
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"peer job {job} failed: {proc.stderr.strip()[-500:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1]), np.load(dst)


def peer_train(out: Any) -> TensorTrain:
    """The peer's cores as a float32 :class:`TensorTrain` (identity order)."""
    return TensorTrain([np.asarray(out[f"core{k}"], np.float32) for k in range(int(out["n"]))])


def swept_right(tt: TensorTrain) -> bool:
    """Whether ``tt`` came from a right-to-left sweep: its cores 2..N-1 are right-orthonormal
    (``G G^T = I`` over each core's last two axes; core 1 need not be), where a left sweep
    leaves its last core holding the norm."""
    for core in tt.cores[2:]:
        g = np.asarray(core, np.float64).reshape(core.shape[0], -1)
        if not np.allclose(g @ g.T, np.eye(g.shape[0]), atol=1e-3):
            return False
    return True


def mark(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64, help="texels along x and y")
    ap.add_argument("--eps", type=float, default=0.03)
    ap.add_argument("--material", default="corduroy", choices=ttcore.btf.materials())
    ap.add_argument("--seed", type=int, default=7, help="material and query seed")
    ap.add_argument("--queries", type=int, default=1000, help="random texels")
    ap.add_argument("--skip-peers", action="store_true", help="no tensorly / teneva TT-SVD")
    ap.add_argument("--peer-python", default=str(PEERS_VENV) if PEERS_VENV.exists()
                    else sys.executable, help="interpreter with tensorly and teneva")
    ap.add_argument("--threads", default=_THREADS,
                    help="BLAS threads for all contenders (default 1, see above)")
    args = ap.parse_args(argv)

    print(f"machine: {os.cpu_count()} cores, BLAS threads {_THREADS}, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print(probe(int(_THREADS)).line())
    work = Path(tempfile.mkdtemp(prefix="bench_tt-"))
    t0 = time.perf_counter()
    # an in-memory copy: a cached material is a memory map whose pages would count as RSS
    btf = np.array(ttcore.btf.synthetic(args.material, args.size, seed=args.seed).data)
    f32_bytes = btf.size * 4
    print(f"synthetic BTF {args.material!r} {btf.shape} uint8 ({time.perf_counter() - t0:.1f} s "
          f"to make or load), mean {btf.mean():.1f}, std {btf.std():.1f}; float32 size "
          f"{f32_bytes / 2**20:.0f} MiB")

    # ---- TT-SVD ----------------------------------------------------------------
    with PeakRSS() as mem:
        c_ours = time.process_time()
        # the contenders' thread count, not tt_svd's default "auto" (free cores, at most the
        # configured count, after a 50 ms load probe): the same BLAS threads for everyone
        t_ours, tt = timed(lambda: tt_svd(btf, args.eps, threads=int(_THREADS)))
        c_ours = time.process_time() - c_ours
    # the process's CPU time less the RSS sampler thread's (a psutil call every 2 ms), which
    # the peers' runs (ru_maxrss, no sampler) do not carry
    c_ours -= mem.cpu
    full = tt.full()
    true_err = relative_error(btf, full)
    del full
    norm = float(np.sqrt(np.sum(btf.astype(np.float64) ** 2)))
    print(f"\nttcore.tt_svd(uint8, eps={args.eps}): {t_ours:.2f} s (CPU {c_ours:.2f} s), ranks "
          f"{tt.ranks}, "
          f"{tt.n_params} params, methods {tt.methods}")
    print(f"  error reported {tt.error:.6f}, measured on the dense decode {true_err:.6f}, "
          f"PSNR {psnr_from_relative_error(true_err, norm, btf.size):.2f} dB")
    print(f"  peak RSS increase {mem.peak / 2**20:.0f} MiB = {mem.peak / f32_bytes:.2f}x "
          f"the float32 input")
    uni = tt_svd(btf, args.eps, budget="uniform", threads=int(_THREADS))
    print(f"  uniform budget eps/sqrt(N-1): ranks {uni.ranks}, {uni.n_params} params "
          f"(adaptive needs {tt.n_params / uni.n_params:.2f}x of that), error {uni.error:.6f}")
    del uni

    for target in (0.05, 0.08):
        t_round, rounded = timed(lambda target=target: tt.round(target, relative_to="original"))
        err = relative_error(btf, rounded.full())
        print(f"  round(eps={target}, relative_to='original'): {t_round:.2f} s, ranks "
              f"{rounded.ranks}, {rounded.n_params} params, error bound {rounded.error:.4f}, "
              f"true {err:.4f}")

    results: dict[str, bool] = {}
    if not args.skip_peers:
        # The peers sweep left to right. At equal ranks the direction alone changes the
        # error (corduroy 64 at eps 0.03, exact float64 truncations at ttcore's ranks: 0.02936
        # left to right, 0.02991 right to left), so each peer gets the array in the order
        # that makes its sweep ttcore's - the reversed axes after a right-to-left sweep - and
        # the ranks in that order: the same algorithm at the same ranks, whose errors must
        # agree. tensorly also runs on the array as it is (its natural sweep) for the record.
        right = swept_right(tt)
        src, nat = work / "btf.npy", work / "natural.npy"
        np.save(src, btf.transpose(tuple(range(btf.ndim))[::-1]) if right else btf)
        ranks = tt.ranks[::-1] if right else tt.ranks
        print(f"\nttcore swept {'right to left' if right else 'left to right'}: the peers get "
              f"the array {'with its axes reversed ' if right else ''}and the ranks {ranks}")
        peers = [("tensorly tensor_train", "tensorly-tt", 10, src),
                 ("teneva TT-SVD (matrix_skeleton per bond)", "teneva-svd", 20, src)]
        if right:
            np.save(nat, btf)
            peers.append(("tensorly tensor_train, array as it is", "tensorly-tt", 0, nat))
        for label, job, want, path in peers:
            info, out = run_peer(args.peer_python, job, path, ranks if path == src
                                 else tt.ranks)
            peer = peer_train(out)
            del out
            reversed_axes = right and path == src
            dense = peer.full()
            p_err = relative_error(btf, dense.transpose(tuple(range(btf.ndim))[::-1])
                                   if reversed_axes else dense)
            del dense
            speed, speed_cpu = info["seconds"] / t_ours, info["cpu_seconds"] / c_ours
            print(f"{label} (float32, ranks {peer.ranks}): {info['seconds']:.2f} s (CPU "
                  f"{info['cpu_seconds']:.2f} s), error {p_err:.6f}, peak RSS of its process "
                  f"{info['peak_rss_gib']:.2f} GiB (load {os.getloadavg()[0]:.1f})")
            print(f"  ratio: ttcore {speed:.1f}x faster ({speed_cpu:.1f}x in CPU time); error "
                  f"{true_err:.6f} vs {p_err:.6f} ({100 * (true_err - p_err) / p_err:+.4f}%)")
            del peer
            if not want:  # the record of the natural sweep: no target
                continue
            results[f"TT-SVD >= {want}x faster than {job}"] = speed >= want
            results[f"TT-SVD >= {want}x faster than {job} in CPU time"] = speed_cpu >= want
            # no worse, up to float32 rounding of the measurement (1e-4 relative)
            results[f"error no worse than {job}'s (+1e-4 relative)"] = (
                true_err <= p_err * (1 + 1e-4))
        for path in (src, nat):
            path.unlink(missing_ok=True)
    results["peak memory <= 2.5x float32 input"] = mem.peak <= 2.5 * f32_bytes

    # ---- random access ---------------------------------------------------------
    rng = np.random.default_rng(args.seed)
    m = args.queries
    xyvl = np.stack([rng.integers(0, btf.shape[ax], m) for ax in (0, 1, 3, 4)], axis=1)
    idx = np.zeros((m, 5), dtype=np.int64)
    idx[:, [0, 1, 3, 4]] = xyvl
    cold = fresh(tt)
    t_cold, _ = timed(lambda: cold.fibers(idx, axis=2))
    t_build, _ = timed(lambda: cold.warm_up(axis=2, queries=m))
    t_warm, ours = timed(lambda: cold.fibers(idx, axis=2), repeat=20)
    all5 = np.repeat(idx, 3, axis=0)
    all5[:, 2] = np.tile(np.arange(3), m)
    t_eval, vals = timed(lambda: cold.evaluate(all5), repeat=10)
    cores = {f"core{k}": np.asarray(c, dtype=np.float32) for k, c in enumerate(tt.cores)}
    np.savez(work / "cores.npz", n=len(cores), idx=all5, **cores)
    info, out = run_peer(args.peer_python, "teneva-get", work / "cores.npz")
    t_ten, ten = info["seconds"], out["values"]
    agree = float(np.max(np.abs(ten.reshape(m, 3) - ours)))
    agree_eval = float(np.max(np.abs(vals.reshape(m, 3) - ours)))
    print(f"\nrandom access, {m} texels x 3 colours (ops/texel {tt.ops_per_texel()} as the paper "
          f"counts):")
    print(f"  ttcore fibers: first call {1e3 * t_cold:.2f} ms (no caches yet); warm_up() "
          f"{1e3 * t_build:.1f} ms; then {1e3 * t_warm:.2f} ms = {1e6 * t_warm / m:.2f} us/texel")
    print(f"  ttcore evaluate on the {3 * m} multi-indices: {1e3 * t_eval:.2f} ms "
          f"(max diff to fibers {agree_eval:.2e})")
    print(f"  teneva.get_many on the {3 * m} multi-indices: {1e3 * t_ten:.2f} ms "
          f"(max diff {agree:.2e})")
    print(f"  ratio: {t_ten / t_warm:.1f}x faster (warm), {t_ten / t_cold:.1f}x (first call)")
    results["random access >= 20x teneva.get_many"] = t_ten / t_warm >= 20

    tt16 = tt.astype(np.float16)
    cold16 = fresh(tt16)
    t16_cold, _ = timed(lambda: cold16.fibers(idx, axis=2))
    cold16.warm_up(axis=2, queries=m)
    t16, _ = timed(lambda: cold16.fibers(idx, axis=2), repeat=20)
    print(f"  float16 storage ({tt16.nbytes() / 2**20:.2f} MiB, storage error "
          f"{tt16.storage_error:.2e}): first call {1e3 * t16_cold:.2f} ms (upcasts the cores "
          f"once), warm {1e3 * t16:.2f} ms")

    # ---- slices ----------------------------------------------------------------
    vls = [(int(rng.integers(0, 81)), int(rng.integers(0, 81))) for _ in range(20)]
    slicer = fresh(tt)
    t_slice_cold, img = timed(lambda: slicer.slice({3: vls[0][0], 4: vls[0][1]}))
    times = []
    for v, li in vls:
        t, img = timed(lambda v=v, li=li: slicer.slice({3: v, 4: li}))
        times.append(t)
    t_slice = float(np.median(times))
    print(f"\nfull {img.shape} RGB slice: {1e3 * t_slice:.2f} ms median over 20 (v, l), "
          f"max {1e3 * max(times):.2f} ms, first {1e3 * t_slice_cold:.2f} ms")
    results["64x64 RGB slice < 5 ms"] = t_slice < 0.005

    shutil.rmtree(work, ignore_errors=True)
    print("\ntargets:")
    for name, ok in results.items():
        print(f"  {name}: {mark(ok)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
