"""Full-resolution compression: time, peak memory and error on 2 cores (issue 7).

A full-size synthetic material (256 x 256 x 3 x 81 x 81 uint8, 1.29e9 values,
memory-mapped from the cache) is compressed by

* ``tt``     - :func:`ttcore.tt_svd` at the eps that gives the target PSNR
  (about 30 dB, computed exactly from ``||A||``: ``RMSE = eps ||A|| / sqrt(n)``);
* ``tucker`` - :func:`ttcore.tucker` (ST-HOSVD + 3 HOOI iterations) at the
  paper-shaped ranks ``(R, R, 3, r, r)`` for the same error;

each in a fresh subprocess, so the peak resident memory the OS reports
(``ru_maxrss`` of the child) belongs to that contender alone. It includes the
touched pages of the memory-mapped uint8 input (1.3 GB at full size).

With ``--peer-size S`` the same two jobs also run at S x S texels against
tensorly's ``tensor_train`` (at the TT ranks ttcore found) and ``tucker`` (same
ranks, HOSVD init, 3 iterations) in the same run, reported as ratios.

Usage::

    PYTHONPATH=. python benchmarks/bench_full.py [--material corduroy] [--size 256]
        [--psnr 30] [--peer-size 128] [--skip-full] [--timeout 1800]
        [--tucker-ranks 236,236,3,75,75] [--peer-tucker-ranks 118,118,3,75,75]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def _norm2(a: np.ndarray) -> float:
    flat = a.reshape(a.shape[0], -1)
    total = 0.0
    for i in range(flat.shape[0]):
        row = flat[i].astype(np.float64)
        total += float(row @ row)
    return total


def _material(name: str, size: int) -> Any:
    from ttcore.btf import synthetic

    return synthetic(name, size=size)


def worker(job: str, material: str, size: int, psnr: float, tt_ranks: list[int] | None,
           tucker_ranks: list[int] | None) -> dict[str, Any]:
    """Run one contender in this process and return its measurements."""
    import ttcore
    from ttcore.decompositions.tucker import paper_ranks

    t0 = time.perf_counter()
    btf = _material(material, size)
    a = btf.data
    t_load = time.perf_counter() - t0
    n = a.size
    norm = math.sqrt(_norm2(a))
    # target relative error for the PSNR: RMSE = 255 / 10^(psnr/20) = eps * ||A|| / sqrt(n)
    eps = 255.0 / 10 ** (psnr / 20) * math.sqrt(n) / norm
    out: dict[str, Any] = {"job": job, "shape": list(a.shape), "eps": eps, "load_s": t_load}
    t0 = time.perf_counter()
    if job == "tt":
        res = ttcore.tt_svd(a, eps)
        out.update(ranks=list(res.ranks), error=res.error, methods=list(res.methods))
    elif job == "tucker":
        ranks = tuple(tucker_ranks) if tucker_ranks else paper_ranks(
            a.shape, target_error=eps, array=a)
        t_pick = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = ttcore.tucker(a, ranks=ranks, iters=3)
        out.update(ranks=list(res.ranks), error=res.error, rank_pick_s=t_pick,
                   errors_per_iteration=list(res.errors_per_iteration))
    elif job == "tensorly-tt":
        import tensorly as tl
        from tensorly.decomposition import tensor_train

        tl.set_backend("numpy")
        af = a.astype(np.float32)
        t0 = time.perf_counter()
        cores = tensor_train(af, rank=[1, *tt_ranks, 1])
        out["seconds"] = time.perf_counter() - t0
        rec = tl.tt_to_tensor(cores)
        out.update(ranks=[int(c.shape[2]) for c in cores[:-1]],
                   error=float(np.linalg.norm(rec - af) / np.linalg.norm(af)))
        return out | _rss()
    elif job == "tensorly-tucker":
        import tensorly as tl
        from tensorly.decomposition import tucker as tl_tucker

        tl.set_backend("numpy")
        af = a.astype(np.float32)
        t0 = time.perf_counter()
        core, factors = tl_tucker(af, rank=list(tucker_ranks), init="svd", n_iter_max=3,
                                  tol=0)
        out["seconds"] = time.perf_counter() - t0
        rec = tl.tucker_to_tensor((core, factors))
        out.update(ranks=list(core.shape),
                   error=float(np.linalg.norm(rec - af) / np.linalg.norm(af)))
        return out | _rss()
    else:
        raise SystemExit(f"unknown job {job}")
    out["seconds"] = time.perf_counter() - t0
    out["nbytes_f16"] = res.nbytes("float16")
    out["psnr"] = 20 * math.log10(255.0 / (res.error * norm / math.sqrt(n)))
    return out | _rss()


def _rss() -> dict[str, float]:
    return {"peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def run(job: str, args: argparse.Namespace, size: int, **extra: Any) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--worker", job, "--material", args.material,
           "--size", str(size), "--psnr", str(args.psnr)]
    for key in ("tt_ranks", "tucker_ranks"):
        if extra.get(key):
            cmd += [f"--{key.replace('_', '-')}", ",".join(map(str, extra[key]))]
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env,
                              timeout=args.timeout)
    except subprocess.TimeoutExpired:
        return {"job": job, "failed": f"timed out after {args.timeout:.0f} s",
                "timed_out": True}
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"job": job, "failed": tail}
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = wall
    # 1-minute load average before and after (2 cores: above 2 the job shared the CPUs)
    res["load"] = (round(load0, 2), round(os.getloadavg()[0], 2))
    return res


def _line(r: dict[str, Any]) -> str:
    if "failed" in r:
        return f"{r['job']:16s} FAILED: {r['failed']}"
    psnr = f"{r['psnr']:6.2f} dB" if "psnr" in r else "        "
    return (f"{r['job']:16s} {r['seconds']:8.1f} s  peak RSS {r['peak_rss_gib']:5.2f} GiB  "
            f"error {r['error']:.5f} (eps {r['eps']:.5f})  {psnr}  ranks {r['ranks']}  "
            f"load {r['load'][0]:.1f} -> {r['load'][1]:.1f}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--material", default="corduroy")
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--psnr", type=float, default=30.0)
    p.add_argument("--peer-size", type=int, default=0)
    p.add_argument("--skip-full", action="store_true")
    p.add_argument("--full-jobs", default="tt,tucker",
                   help="full-size jobs to run, comma-separated (default tt,tucker)")
    p.add_argument("--timeout", type=float, default=3600)
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--tt-ranks", help=argparse.SUPPRESS)
    p.add_argument("--tucker-ranks", help="Tucker ranks at full size, e.g. 236,236,3,75,75 "
                   "(default: paper_ranks for the target PSNR)")
    p.add_argument("--peer-tucker-ranks", help="Tucker ranks at the peer size, e.g. "
                   "118,118,3,75,75 (default: paper_ranks for the target PSNR)")
    args = p.parse_args()

    def ints(s: str | None) -> list[int] | None:
        return [int(x) for x in s.split(",")] if s else None

    if args.worker:
        res = worker(args.worker, args.material, args.size, args.psnr, ints(args.tt_ranks),
                     ints(args.tucker_ranks))
        print(json.dumps(res))
        return 0

    import scipy

    print(f"# bench_full: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}")
    print(f"# command: {' '.join(sys.argv)}")
    print(f"# {time.strftime('%H:%M:%S')} load {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    if not args.skip_full:
        # generate (or map from the cache) once before timing anything
        t0 = time.perf_counter()
        _material(args.material, args.size)
        print(f"material {args.material} {args.size}x{args.size}: ready in "
              f"{time.perf_counter() - t0:.1f} s (generation or cache)")
        print(f"## full size {args.size} x {args.size} x 3 x 81 x 81, target {args.psnr} dB")
        f32 = args.size * args.size * 3 * 81 * 81 * 4 / 2**30
        for job in args.full_jobs.split(","):
            r = run(job, args, args.size, tucker_ranks=ints(args.tucker_ranks))
            print(_line(r), flush=True)
            if "failed" not in r:
                ok_t = r["seconds"] < 180
                ok_m = r["peak_rss_gib"] < 6
                ok_e = r["error"] <= r["eps"] * (1 + 1e-4) if job == "tt" else True
                print(f"    targets: time < 180 s {'met' if ok_t else 'NOT met'}; peak < 6 GiB "
                      f"(float32 copy would be {f32:.2f} GiB) {'met' if ok_m else 'NOT met'}"
                      + (f"; error <= eps {'met' if ok_e else 'NOT met'}" if job == "tt" else
                         f"; HOOI errors per iteration {r.get('errors_per_iteration')}"))
    if args.peer_size:
        s = args.peer_size
        _material(args.material, s)
        print(f"## peers at {s} x {s} x 3 x 81 x 81, target {args.psnr} dB (same run)")
        tt = run("tt", args, s)
        tk = run("tucker", args, s, tucker_ranks=ints(args.peer_tucker_ranks))
        print(_line(tt))
        print(_line(tk), flush=True)
        peers = (("Tucker", "tucker", "tensorly-tucker", tk, "tucker_ranks"),
                 ("TT-SVD", "tensor_train", "tensorly-tt", tt, "tt_ranks"))
        for label, peer_name, job, ours, key in peers:
            if "failed" in ours:
                continue
            peer = run(job, args, s, **{key: ours["ranks"]})
            print(_line(peer), flush=True)
            if peer.get("timed_out"):       # still a measurement: a lower bound on the ratio
                print(f"    {label} speed-up over tensorly.{peer_name}: more than "
                      f"{args.timeout / ours['seconds']:.1f}x (it did not finish in "
                      f"{args.timeout:.0f} s)")
            elif "failed" not in peer:
                print(f"    {label} speed-up over tensorly.{peer_name}: "
                      f"{peer['seconds'] / ours['seconds']:.1f}x; error {ours['error']:.5f} vs "
                      f"{peer['error']:.5f}; peak RSS {ours['peak_rss_gib']:.2f} vs "
                      f"{peer['peak_rss_gib']:.2f} GiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
