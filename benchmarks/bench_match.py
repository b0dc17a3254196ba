"""Table 1's TT(1) and TT(2) (issue 21): each found in at most 2x one TT-SVD at its tolerance.

On a synthetic material (corduroy, ``--size`` texels), a Tucker (HOSVD + 3 HOOI) at
paper-shaped ranks (``--tucker-ranks``, default the paper's N-SVD ranks with the spatial
ones scaled to the size) is matched by :func:`ttcore.codec.match_tucker`: TT(1) (the
smallest TT at the Tucker's PSNR) and TT(2) (the best PSNR at the Tucker's size). Each
row's search time (``t_row_s`` in its settings: its TT-SVD(s), roundings and error
measurements; TT(2)'s include TT(1)'s TT-SVD, which its size model starts from) is set
against one plain :func:`ttcore.tt_svd` at that row's own tolerance (the relative error
it reached), timed in the same run right after, in wall and in CPU seconds (the CPU
ratio is what a loaded machine cannot distort; the target counts as met when either is
within 2x, and both are printed). A machine probe opens the run.

Run: ``PYTHONPATH=. python benchmarks/bench_match.py [--size 64]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# One BLAS thread for every timing, as bench_tt.py: on the loaded 2-core machine OpenBLAS's
# two threads made TT(2)'s row 6.6x one TT-SVD in CPU time (spinning), 2.2x with one.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _probe import probe  # noqa: E402

import ttcore.btf  # noqa: E402
from ttcore import codec, tt_svd  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--material", default="corduroy", choices=ttcore.btf.materials())
    ap.add_argument("--tucker-ranks", default=None, help="e.g. 24,24,3,30,30")
    a = ap.parse_args(argv)
    print(f"# {' '.join(sys.argv)}")
    print(probe(1).line())
    btf = ttcore.btf.synthetic(a.material, a.size)
    r_xy = max(4, round(96 * a.size / 256))
    ranks = (tuple(int(r) for r in a.tucker_ranks.split(",")) if a.tucker_ranks
             else (r_xy, r_xy, 3, 30, 30))
    t0 = time.perf_counter()
    nsvd = codec.compress(btf, "tucker", ranks=ranks)
    print(f"{a.material} {btf.shape}: N-SVD {ranks} in {time.perf_counter() - t0:.1f} s, "
          f"PSNR {nsvd.metrics['psnr']:.2f} dB, {nsvd.metrics['nbytes'] / 2**20:.2f} MiB, "
          f"relative error {nsvd.metrics['relative_error']:.5f}")
    t0 = time.perf_counter()
    tt1, tt2 = codec.match_tucker(btf, nsvd)
    t_match = time.perf_counter() - t0
    print(f"match_tucker: {t_match:.1f} s for both rows (load {os.getloadavg()[0]:.2f})")
    ok = True
    for label, row in (("TT(1)", tt1), ("TT(2)", tt2)):
        m, st = row.metrics, row.settings
        eps = float(m["relative_error"])
        t_own, c_own = time.perf_counter(), time.process_time()
        own = tt_svd(btf.data, eps, order=row.order)
        t_own, c_own = time.perf_counter() - t_own, time.process_time() - c_own
        ratio, cpu_ratio = st["t_row_s"] / t_own, st["t_row_cpu_s"] / c_own
        met = ratio <= 2.0 or cpu_ratio <= 2.0
        ok &= met
        print(f"{label}: ranks {row.ranks}, PSNR {m['psnr']:.2f} dB, "
              f"{m['nbytes'] / 2**20:.2f} MiB; found in {st['t_row_s']:.1f} s (CPU "
              f"{st['t_row_cpu_s']:.1f} s; its TT-SVD at eps {st['eps_svd']:.4g}: "
              f"{st['t_svd_s']:.1f} s, rounding eps {st['eps']:.3g}, "
              f"{st['roundings_tried']} roundings, {st['errors_measured']} errors measured"
              + (f", {st['tt_svd_runs']} TT-SVD run(s) of its own" if "tt_svd_runs" in st
                 else "") + ")")
        print(f"    one TT-SVD at its tolerance {eps:.5f}: {t_own:.1f} s (CPU {c_own:.1f} s, "
              f"ranks {own.ranks}); ratio {ratio:.2f} wall, {cpu_ratio:.2f} CPU - target <= 2: "
              f"{'met' if met else 'NOT MET'} (load {os.getloadavg()[0]:.2f})")
    checks = (tt1.metrics["psnr"] >= nsvd.metrics["psnr"],
              tt2.metrics["nbytes"] <= nsvd.metrics["nbytes"])
    print(f"TT(1) PSNR >= N-SVD's: {checks[0]}; TT(2) size <= N-SVD's: {checks[1]}")
    return 0 if ok and all(checks) else 1


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
