"""Issue 3 benchmark: ttcore.tucker against tensorly's tucker, in one run, as ratios.

On a 64 x 64 x 3 x 81 x 81 synthetic BTF (uint8), at ranks (24, 24, 3, 32, 32),
HOSVD initialisation and 3 HOOI iterations for both:

- time: ttcore at least 5x faster than ``tensorly.decomposition.tucker``;
- relative error (measured on the dense reconstruction) no worse than tensorly's;
- peak memory allocated during the call (tracemalloc: numpy's buffers) at most
  2x the float32 input;
- random access (1000 random texels, 3 colours each, the paper's T_R) and the
  paper's operation count; with ``ttcore.tt_svd`` available, the TT-vs-Tucker
  random-access ratio at matched PSNR (the paper reports TT up to 25x faster).

Run: ``PYTHONPATH=. python benchmarks/bench_tucker.py [--size 64] [--material NAME]``.
The data come from ``ttcore.btf.synthetic`` (cached on disk after the first run).
"""

from __future__ import annotations

import argparse
import math
import os
import time
import tracemalloc

import numpy as np

import ttcore
from ttcore.metrics import psnr, psnr_from_relative_error, relative_error


def measure(fn):
    """Run ``fn()``; return (result, seconds, peak bytes newly allocated during the call)."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    base, _ = tracemalloc.get_traced_memory()
    t0 = time.perf_counter()
    try:
        out = fn()
        dt = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return out, dt, peak - base


def random_access_ms(decomp, idx, min_repeats=5, max_repeats=50, budget_s=1.0):
    """Best-of mean milliseconds per texel to decode ``len(idx)`` texels (all colours).

    Repeats until ``budget_s`` seconds are spent (between ``min_repeats`` and
    ``max_repeats`` times) and keeps the fastest, to see through the load of a
    shared machine.
    """
    decomp.fibers(idx[:2], axis=2)  # build the evaluation cache (upcast) once
    best, spent, n = math.inf, 0.0, 0
    while n < min_repeats or (spent < budget_s and n < max_repeats):
        t0 = time.perf_counter()
        decomp.fibers(idx, axis=2)
        dt = time.perf_counter() - t0
        best, spent, n = min(best, dt), spent + dt, n + 1
    return 1e3 * best / len(idx)


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--material", default=None,
                    help="a ttcore.btf.materials() name (default: the default material)")
    ap.add_argument("--ranks", type=int, nargs=5, default=[24, 24, 3, 32, 32])
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--no-peer", action="store_true",
                    help="skip tensorly (quick look at the TT comparison only; no targets)")
    args = ap.parse_args()
    ranks = tuple(args.ranks)

    from ttcore.btf.synthetic import DEFAULT_MATERIAL, synthetic

    t0 = time.perf_counter()
    btf = synthetic(args.material or DEFAULT_MATERIAL, size=args.size)
    a8 = np.ascontiguousarray(btf.data)
    a32 = a8.astype(np.float32)
    print(f"data: synthetic BTF {btf.name!r} {a8.shape} uint8 "
          f"({time.perf_counter() - t0:.1f} s to make or load); "
          f"float32 input {a32.nbytes / 2**20:.1f} MiB; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"ranks {ranks}, HOSVD init + {args.iters} HOOI iterations for both\n")

    ours, t_ours, m_ours = measure(lambda: ttcore.tucker(a8, ranks=ranks, iters=args.iters))
    _, t_ours32, m_ours32 = measure(lambda: ttcore.tucker(a32, ranks=ranks, iters=args.iters))

    ours_full = ours.full()
    e_ours = relative_error(a32, ours_full)
    del ours_full
    if args.no_peer:
        t_tl = m_tl = e_tl = math.nan
    else:
        import tensorly as tl
        from tensorly.decomposition import tucker as tl_tucker

        tl.set_backend("numpy")
        tl_res, t_tl, m_tl = measure(lambda: tl_tucker(
            tl.tensor(a32), rank=list(ranks), n_iter_max=args.iters, init="svd", tol=0))
        tl_full = tl.tucker_to_tensor(tl_res)
        e_tl = relative_error(a32, tl_full)
        del tl_full, tl_res

    print(f"{'':24s}{'time (s)':>10s}{'peak (MiB)':>12s}{'peak/input':>12s}{'rel. error':>12s}")
    print(f"{'ttcore.tucker (uint8)':24s}{t_ours:10.2f}{m_ours / 2**20:12.1f}"
          f"{m_ours / a32.nbytes:12.2f}{e_ours:12.8f}")
    print(f"{'ttcore.tucker (float32)':24s}{t_ours32:10.2f}{m_ours32 / 2**20:12.1f}"
          f"{m_ours32 / a32.nbytes:12.2f}{'':>12s}")
    print(f"{'tensorly tucker':24s}{t_tl:10.2f}{m_tl / 2**20:12.1f}"
          f"{m_tl / a32.nbytes:12.2f}{e_tl:12.8f}")
    print(f"ttcore errors per iteration: "
          f"{', '.join(f'{e:.6f}' for e in ours.errors_per_iteration)} "
          f"(reported {ours.error:.6f}, dense check {e_ours:.6f})\n")

    speed = t_tl / t_ours
    print(f"target: >= 5x faster than tensorly:     {speed:6.1f}x   {verdict(speed >= 5)}")
    print(f"target: error no worse than tensorly's: {e_ours:.8f} vs {e_tl:.8f}   "
          f"{verdict(e_ours <= e_tl * (1 + 1e-6))}")
    print(f"target: peak <= 2x float32 input:       {m_ours / a32.nbytes:6.2f}x   "
          f"{verdict(m_ours <= 2 * a32.nbytes)}\n")

    # ---- storage and random access ----
    h = ours.astype(np.float16)
    p_h = psnr(a32, h.full())
    norm = float(np.linalg.norm(a32.reshape(-1).astype(np.float64)))
    p32 = psnr_from_relative_error(ours.error, norm, a32.size)
    rng = np.random.default_rng(0)
    idx = np.stack([rng.integers(0, s, 1000) for s in a8.shape], axis=1)
    tr_tucker = random_access_ms(h, idx)
    print(f"Tucker float16: {h.nbytes() / 2**20:.2f} MiB, ratio {h.compression_ratio():.0f}:1, "
          f"storage error {h.storage_error:.2e}, PSNR {p32:.2f} dB (float32) / {p_h:.2f} dB "
          f"(float16, dense)")
    print(f"Tucker random access: {tr_tucker * 1e3:.1f} us/texel (1000 random texels, "
          f"3 colours), {h.ops_per_texel():,} operations/texel as the paper counts")

    if not hasattr(ttcore, "tt_svd"):
        print("TT vs Tucker random access at matched PSNR: not measured "
              "(ttcore.tt_svd is not on main yet)")
        return
    tt, t_tt, _ = measure(lambda: ttcore.tt_svd(a8, ours.error))
    tt16 = tt.astype(np.float16)
    p_tt = psnr(a32, tt16.full())
    tr_tt = random_access_ms(tt16, idx)
    print(f"TT at eps={ours.error:.4f}: ranks {tt.ranks}, {tt16.nbytes() / 2**20:.2f} MiB, "
          f"PSNR {p_tt:.2f} dB (float16, dense), {t_tt:.1f} s to build")
    print(f"TT random access: {tr_tt * 1e3:.1f} us/texel, {tt16.ops_per_texel():,} operations")
    print(f"TT-vs-Tucker random-access speed-up at matched PSNR: {tr_tucker / tr_tt:.1f}x "
          f"(operations ratio {h.ops_per_texel() / max(1, tt16.ops_per_texel()):.1f}x; the paper "
          "reports up to 25x)")


if __name__ == "__main__":
    main()
