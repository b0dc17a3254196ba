"""Benchmark of the TT engine against its peers, in one run (issue 2's "Must show").

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_tt.py            # 64 x 64 x 3 x 81 x 81, eps 0.03
    PYTHONPATH=. python benchmarks/bench_tt.py --size 32 --skip-tensorly   # quick look
    PYTHONPATH=. python benchmarks/bench_tt.py --threads 2                 # BLAS threads

Compares, on a realistic synthetic BTF (``ttcore.btf.synthetic``, corduroy by
default):

- ``ttcore.tt_svd`` (from the uint8 array) against
  ``tensorly.decomposition.tensor_train`` (given the float32 array and the
  ranks ttcore chose): wall time, relative error, peak resident memory;
- ``TensorTrain.fibers`` (1000 random texels, 3 colours each) against
  ``teneva.get_many`` on the same cores (3000 multi-indices);
- one full 64 x 64 RGB slice ``slice({3: v, 4: l})``.

Peak memory is the resident set size sampled from the OS every 2 ms during the
call, minus the size before it. Times drift on a shared machine; the ratios in
one run are what to compare.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import threading
import time
from collections.abc import Callable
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

import ttcore.btf  # noqa: E402
from ttcore import TensorTrain, tt_svd  # noqa: E402
from ttcore.metrics import psnr_from_relative_error, relative_error  # noqa: E402


class PeakRSS:
    """Context manager sampling the process RSS in a thread; ``peak`` = max increase (bytes)."""

    def __init__(self, interval: float = 0.002) -> None:
        self.proc = psutil.Process()
        self.interval = interval
        self.peak = 0
        self._stop = threading.Event()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss - self.base)
            time.sleep(self.interval)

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


def teneva_get_many(cores: list[np.ndarray], idx: np.ndarray) -> np.ndarray:
    """``teneva.get_many`` in batches so its per-core gathers stay below ~256 MB."""
    import teneva

    biggest = max(c.shape[0] * c.shape[2] for c in cores)
    batch = max(1, (256 << 20) // (4 * biggest))
    return np.concatenate([teneva.get_many(cores, idx[s:s + batch])
                           for s in range(0, idx.shape[0], batch)])


def mark(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64, help="texels along x and y")
    ap.add_argument("--eps", type=float, default=0.03)
    ap.add_argument("--material", default="corduroy", choices=ttcore.btf.materials())
    ap.add_argument("--seed", type=int, default=7, help="material and query seed")
    ap.add_argument("--queries", type=int, default=1000, help="random texels")
    ap.add_argument("--skip-tensorly", action="store_true")
    ap.add_argument("--threads", default=_THREADS,
                    help="BLAS threads for all contenders (default 1, see above)")
    args = ap.parse_args(argv)

    print(f"machine: {os.cpu_count()} cores, BLAS threads {_THREADS}, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    t0 = time.perf_counter()
    # an in-memory copy: a cached material is a memory map whose pages would count as RSS
    btf = np.array(ttcore.btf.synthetic(args.material, args.size, seed=args.seed).data)
    f32_bytes = btf.size * 4
    print(f"synthetic BTF {args.material!r} {btf.shape} uint8 ({time.perf_counter() - t0:.1f} s "
          f"to make or load), mean {btf.mean():.1f}, std {btf.std():.1f}; float32 size "
          f"{f32_bytes / 2**20:.0f} MiB")

    # ---- TT-SVD ----------------------------------------------------------------
    with PeakRSS() as mem:
        t_ours, tt = timed(lambda: tt_svd(btf, args.eps))
    full = tt.full()
    true_err = relative_error(btf, full)
    del full
    norm = float(np.sqrt(np.sum(btf.astype(np.float64) ** 2)))
    print(f"\nttcore.tt_svd(uint8, eps={args.eps}): {t_ours:.2f} s, ranks {tt.ranks}, "
          f"{tt.n_params} params, methods {tt.methods}")
    print(f"  error reported {tt.error:.6f}, measured on the dense decode {true_err:.6f}, "
          f"PSNR {psnr_from_relative_error(true_err, norm, btf.size):.2f} dB")
    print(f"  peak RSS increase {mem.peak / 2**20:.0f} MiB = {mem.peak / f32_bytes:.2f}x "
          f"the float32 input")
    uni = tt_svd(btf, args.eps, budget="uniform")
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
    if not args.skip_tensorly:
        import tensorly as tl
        from tensorly.decomposition import tensor_train

        tl.set_backend("numpy")
        a32 = btf.astype(np.float32)
        rank = [1, *tt.ranks, 1]
        with PeakRSS() as mem_tl:
            t_tl, factors = timed(lambda: tensor_train(a32, rank=rank))
        tl_full = tl.tt_to_tensor(factors)
        tl_err = relative_error(a32, tl_full)
        del tl_full, factors, a32
        print(f"tensorly tensor_train(float32, rank={rank}): {t_tl:.2f} s, error {tl_err:.6f}, "
              f"peak RSS increase {mem_tl.peak / 2**20:.0f} MiB "
              f"({mem_tl.peak / f32_bytes:.2f}x)")
        speed = t_tl / t_ours
        err_gap = abs(true_err - tl_err) / tl_err
        print(f"  ratio: ttcore {speed:.1f}x faster; error differs by {100 * err_gap:.3f}%")
        results["TT-SVD >= 5x faster than tensorly"] = speed >= 5
        results["error within 1% of tensorly's"] = err_gap <= 0.01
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
    cores = [np.asarray(c, dtype=np.float32) for c in tt.cores]
    t_ten, ten = timed(lambda: teneva_get_many(cores, all5), repeat=3)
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

    print("\ntargets:")
    for name, ok in results.items():
        print(f"  {name}: {mark(ok)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
