"""Peers for the Table-1 run: tensorly's TT and Tucker and teneva's TT on the same tensors.

For every material of a ``ttbtf bench table1 --out DIR`` run (read from
``DIR/table1.json``), at that run's size or at ``--size N`` texels a side when the
peers cannot handle the run's (tensorly holds float64 copies: a full-size BTF would
need tens of GB), with the N-SVD's spatial ranks scaled by ``N / X``:

* ttcore's TT-SVD at the tolerance of the N-SVD row's PSNR, tensorly's
  ``tensor_train`` at the ranks ttcore found, teneva's ``svd`` at the same tolerance;
* ttcore's Tucker at the N-SVD ranks against tensorly's ``tucker`` (HOSVD init, 3
  iterations), reusing the contenders of ``benchmarks/bench_full.py``.

Reported as time ratios (peer / ttcore) and error differences (peer - ttcore), written
as ``DIR/peers.md`` and ``DIR/peers.json`` (docs/make_results.py includes the table).

Usage: ``PYTHONPATH=. python benchmarks/bench_table1_peers.py [--results docs/results]
[--size 64]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_full import _material, worker  # noqa: E402


def teneva_tt(material: str, size: int, eps: float) -> dict[str, Any]:
    """teneva's TT-SVD at relative tolerance ``eps``: time, ranks, measured error.

    teneva's ``e`` is an absolute bound on each step's discarded singular values, so the
    relative tolerance is spread as Oseledets' TT-SVD does: ``eps ||A|| / sqrt(d - 1)``.
    """
    import teneva

    a = _material(material, size).data.astype(np.float64)
    tol = eps * float(np.linalg.norm(a)) / math.sqrt(a.ndim - 1)
    t0 = time.perf_counter()
    cores = teneva.svd(a, e=tol)
    seconds = time.perf_counter() - t0
    rec = teneva.full(cores)
    return {"job": "teneva-tt", "seconds": seconds,
            "ranks": [int(c.shape[2]) for c in cores[:-1]],
            "error": float(np.linalg.norm(rec - a) / np.linalg.norm(a))}


def scaled_ranks(ranks: list[int], shape: list[int], size: int) -> list[int]:
    """The N-SVD ranks for a ``size`` x ``size`` cut: spatial ranks scaled, the rest kept."""
    return [max(1, min(size, round(r * size / n))) if k < 2 else int(r)
            for k, (r, n) in enumerate(zip(ranks, shape, strict=True))]


def run_material(res: dict[str, Any], size: int | None = None) -> dict[str, Any]:
    """All contenders on one material of the Table-1 run (at ``size`` texels a side)."""
    name, run_size = res["material"], res["shape"][0]
    size = run_size if size is None else size
    nsvd = res["rows"][0]
    psnr = nsvd["psnr"]
    ranks = scaled_ranks(list(nsvd["ranks"]), list(res["shape"]), size)
    tt = worker("tt", name, size, psnr, None, None)
    ptt = worker("tensorly-tt", name, size, psnr, tt["ranks"], None)
    ten = teneva_tt(name, size, tt["eps"])
    tk = worker("tucker", name, size, psnr, None, ranks)
    ptk = worker("tensorly-tucker", name, size, psnr, None, ranks)
    return {"material": name, "shape": [size, size, *res["shape"][2:]],
            "run_shape": res["shape"], "tucker_ranks": ranks, "tt": tt, "tensorly_tt": ptt,
            "teneva_tt": ten, "tucker": tk, "tensorly_tucker": ptk}


def to_markdown(out: list[dict[str, Any]]) -> str:
    """One line per material: ttcore's times and errors, each peer as time ratio and error diff."""
    lines = ["| Material | Size | ttcore TT (s) | TT error | tensorly TT time / error diff | "
             "teneva TT time / error diff (ranks) | ttcore Tucker (s) | Tucker error | "
             "tensorly Tucker time / error diff |", "|" + "---|" * 9]
    for o in out:
        tt, tk = o["tt"], o["tucker"]

        def vs(peer: dict[str, Any], base: dict[str, Any]) -> str:
            return (f"{peer['seconds'] / base['seconds']:.2f}x / "
                    f"{peer['error'] - base['error']:+.2e}")

        lines.append(f"| {o['material']} | {o['shape'][0]}^2 | {tt['seconds']:.2f} | "
                     f"{tt['error']:.4f} | "
                     f"{vs(o['tensorly_tt'], tt)} | {vs(o['teneva_tt'], tt)} "
                     f"(max {max(o['teneva_tt']['ranks'])} vs {max(tt['ranks'])}) | "
                     f"{tk['seconds']:.2f} | {tk['error']:.4f} | "
                     f"{vs(o['tensorly_tucker'], tk)} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=Path("docs/results"))
    ap.add_argument("--size", type=int, default=None,
                    help="texels a side for the peers (default: the run's, at most 64)")
    args = ap.parse_args()
    obj = json.loads((args.results / "table1.json").read_text(encoding="utf-8"))
    out = []
    for res in obj["results"]:
        size = args.size if args.size is not None else min(64, res["shape"][0])
        out.append(run_material(res, size))
        print(to_markdown(out[-1:]).splitlines()[-1], flush=True)
    md = to_markdown(out)
    (args.results / "peers.md").write_text(md + "\n", encoding="utf-8")
    (args.results / "peers.json").write_text(json.dumps(out, indent=1, default=float) + "\n",
                                             encoding="utf-8")
    print(md)
    return 0 if all(math.isfinite(o["tt"]["error"]) for o in out) else 1


if __name__ == "__main__":
    sys.exit(main())
