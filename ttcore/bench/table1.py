"""The seed paper's Table 1 (N-SVD, TT(1), TT(2), ...) and speed/accuracy sweeps, numpy only.

For one BTF, :func:`table1` makes the paper's rows from the registry of methods: the
baseline (:func:`ttcore.methods.baseline`, the N-SVD: Tucker, HOSVD + 3 HOOI iterations,
ranks of the paper's shape ``(R, R, 3, r, r)``), then for every method with a ``match``
its two rows - (1) the smallest result with at least the baseline's PSNR, (2) the best-PSNR
result no larger than it: TT(1), TT(2), PCA(1), PCA(2) - each a :func:`row` dict.
:func:`sweep` adds the curves behind the charts, one per method with a ``sweep`` (TT:
tolerances by rounding one TT-SVD; Tucker: ranks of the paper's shape by compression
ratio; PCA: components by ratio). :func:`to_markdown` and :func:`write_csv` render the
results; :func:`machine` describes where they were measured. The command ``ttbtf bench
table1`` and ``docs/make_results.py`` call these functions; plotting lives in the app
(ttcore never imports matplotlib).
"""

from __future__ import annotations

import csv
import logging
import math
import os
import platform
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy

from .. import codec, methods
from .._version import __version__
from ..btf.dataset import BTF
from ..progress import ProgressCallback, report, scaled

__all__ = [
    "ROW_FIELDS",
    "choose_tucker_ranks",
    "machine",
    "matched_rows",
    "row",
    "sweep",
    "table1",
    "to_markdown",
    "versus_tucker",
    "write_csv",
]

log = logging.getLogger(__name__)

#: Columns of :func:`row` in CSV order.
ROW_FIELDS: tuple[str, ...] = (
    "material", "algorithm", "method", "space_mb", "nbytes", "ranks", "t_decompose_s",
    "t_random_ms", "t_random_single_ms", "ops_per_texel", "ns_per_op", "gflops", "psnr",
    "relative_error", "compression_ratio", "order", "eps")


def row(label: str, compressed: codec.CompressedBTF, material: str | None = None
        ) -> dict[str, Any]:
    """One Table-1 row of a compressed BTF.

    Parameters
    ----------
    label
        The algorithm column, e.g. ``"N-SVD"``, ``"TT (1)"``.
    compressed
        A result of :func:`ttcore.codec.compress` or :func:`ttcore.codec.match_tucker`.
    material
        Material name (default: the compressed BTF's name).

    Returns
    -------
    dict
        The paper's columns (``space_mb`` = 2^20 bytes at the storage dtype,
        ``ranks``, ``t_decompose_s``, ``t_random_ms`` per texel with all
        colours, ``ops_per_texel``, ``psnr``) plus ``ns_per_op`` (measured T_R
        over the operation count) and ``gflops`` (operations per second in
        10^9), ``method``, ``nbytes``, ``relative_error``, ``compression_ratio``,
        ``order``, ``eps`` and ``t_random_single_ms``.
    """
    m = compressed.metrics
    ops = int(m["ops_per_texel"])
    t_r = float(m["t_random_ms"])
    return {
        "material": material if material is not None else compressed.name,
        "algorithm": label, "method": compressed.method,
        "space_mb": m["nbytes"] / 2**20, "nbytes": int(m["nbytes"]),
        "ranks": list(compressed.ranks), "t_decompose_s": float(m["t_decompose_s"]),
        "t_random_ms": t_r, "t_random_single_ms": m.get("t_random_single_ms"),
        "ops_per_texel": ops,
        "ns_per_op": 1e6 * t_r / ops if ops > 0 else None,
        "gflops": ops / (1e6 * t_r) if t_r > 0 else None,
        "psnr": float(m["psnr"]), "relative_error": float(m["relative_error"]),
        "compression_ratio": m.get("compression_ratio"), "order": compressed.order_names,
        "eps": compressed.settings.get("eps"),
    }


def versus_tucker(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Each row after the first against the first (the N-SVD row).

    Returns
    -------
    list of dict
        ``algorithm``, ``size_ratio`` (row / N-SVD bytes), ``psnr_gain_db``,
        ``t_random_speedup`` (N-SVD T_R / row T_R) and ``ops_ratio`` (N-SVD
        operations / row operations).
    """
    base = rows[0]
    return [{"algorithm": r["algorithm"], "size_ratio": r["nbytes"] / base["nbytes"],
             "psnr_gain_db": r["psnr"] - base["psnr"],
             "t_random_speedup": base["t_random_ms"] / max(r["t_random_ms"], 1e-12),
             "ops_ratio": base["ops_per_texel"] / max(1, r["ops_per_texel"])}
            for r in rows[1:]]


def choose_tucker_ranks(btf: BTF, psnr: float | None = 30.0, min_ratio: float = 10.0,
                        fallback_ratio: float = 25.0,
                        progress: ProgressCallback | None = None
                        ) -> tuple[tuple[int, ...], dict[str, Any]]:
    """N-SVD ranks of the paper's shape: about ``psnr`` dB if that compresses well enough.

    The paper picks ranks for about 30 dB, which at full size is a 30-60:1
    compression. On small cuts a 30 dB Tucker can be as large as the raw data,
    so the rule is: the paper-shaped ranks for ``psnr`` dB when they compress
    at least ``min_ratio``:1 (against 8-bit data, 16-bit coefficients), else
    the largest paper-shaped ranks within ``fallback_ratio``:1.

    Returns
    -------
    (ranks, choice)
        ``choice`` records the rule that applied (``rule``: ``"psnr"`` or
        ``"ratio"``, the targets, and the ratio the PSNR ranks would give).
    """
    choice: dict[str, Any] = {"psnr_target": psnr, "min_ratio": min_ratio,
                              "fallback_ratio": fallback_ratio}
    if psnr is not None:
        try:
            ranks = codec.tucker_ranks_for_psnr(btf, psnr, progress=progress)
        except ValueError as exc:              # PSNR out of reach: fall back to the ratio
            log.info("no %s dB Tucker: %s", psnr, exc)
            ranks = None
        if ranks is not None:
            nbytes = paper_nbytes(btf.shape, ranks)
            ratio = btf.data.size / nbytes
            choice["psnr_ratio"] = ratio
            if ratio >= min_ratio:
                choice["rule"] = "psnr"
                return ranks, choice
    choice["rule"] = "ratio"
    return codec.tucker_ranks_for_ratio(btf, fallback_ratio), choice


def paper_nbytes(shape: Sequence[int], ranks: Sequence[int], itemsize: int = 2) -> int:
    """Stored bytes of a Tucker decomposition (core plus factors) at ``itemsize`` bytes a value."""
    return itemsize * (math.prod(ranks) + sum(int(n) * int(r) for n, r in zip(shape, ranks,
                                                                             strict=True)))


def matched_rows(btf: BTF, reference: codec.CompressedBTF,
                 progress: ProgressCallback | None = None, *,
                 order: str | Sequence[int | str] | None = None,
                 ) -> tuple[list[dict[str, Any]], list[codec.CompressedBTF]]:
    """The baseline ``reference``'s row, then the two matched rows of every method with a
    ``match`` (:func:`ttcore.codec.match`), in listing order; and the results."""
    base = methods.get(reference.method)
    rows = [row(base.table_name, reference, btf.name)]
    results = [reference]
    others = [m for m in methods.all_methods() if m.match is not None]
    for i, m in enumerate(others):
        sub = scaled(progress, i / len(others), (i + 1) / len(others))
        first, second = codec.match(btf, reference, m.name, progress=sub, order=order)
        rows += [row(f"{m.table_name} (1)", first, btf.name),
                 row(f"{m.table_name} (2)", second, btf.name)]
        results += [first, second]
    return rows, results


def table1(btf: BTF, ranks: Sequence[int] | None = None,
           progress: ProgressCallback | None = None, *, psnr: float | None = 30.0,
           min_ratio: float = 10.0, fallback_ratio: float = 25.0
           ) -> tuple[dict[str, Any], tuple[codec.CompressedBTF, ...]]:
    """The paper's rows for one BTF: the baseline (N-SVD), then (1) and (2) per method.

    Parameters
    ----------
    btf
        The BTF.
    ranks
        N-SVD ranks; default :func:`choose_tucker_ranks` with ``psnr``,
        ``min_ratio`` and ``fallback_ratio``.
    progress
        ``progress(fraction, message)``; may cancel.

    Returns
    -------
    (result, compressed)
        ``result``: ``material``, ``shape``, ``encoding``, ``choice`` (how the
        N-SVD ranks were chosen), ``rows`` (:func:`matched_rows`), ``vs_tucker``
        (:func:`versus_tucker`), ``seconds``; and the compressed results in row order.
    """
    t0 = time.perf_counter()
    base = methods.baseline()
    if ranks is None:
        ranks, choice = choose_tucker_ranks(btf, psnr, min_ratio, fallback_ratio,
                                            progress=scaled(progress, 0.0, 0.1))
    else:
        choice = {"rule": "given"}
    choice["ranks"] = [int(r) for r in ranks]
    report(progress, 0.1, f"{base.table_name} {tuple(ranks)} of {btf.name}")
    ref = codec.compress(btf, base.name, ranks=ranks, progress=scaled(progress, 0.1, 0.3))
    rows, results = matched_rows(btf, ref, scaled(progress, 0.3, 1.0))
    result = {"material": btf.name, "shape": list(btf.shape), "encoding": btf.encoding,
              "choice": choice, "rows": rows, "vs_tucker": versus_tucker(rows),
              "seconds": time.perf_counter() - t0}
    return result, tuple(results)


def sweep(btf: BTF, eps: Sequence[float] | None = None, ratios: Sequence[float] | None = None,
          progress: ProgressCallback | None = None, *,
          only: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Speed/accuracy curves: every method's sweep (``Method.sweep``) as :func:`row` dicts.

    A method sweeping tolerances takes ``eps``, one sweeping compression ratios takes
    ``ratios`` (``None``: the method's own default points); every point is stored at
    float16 and measured exactly against ``btf`` (:func:`ttcore.codec.wrap`).
    ``only``: the names of the methods to sweep (``None``: every method with a sweep).

    Raises
    ------
    ValueError
        If ``only`` names an unknown method or one without a sweep (the message lists
        the methods that have one).

    Returns
    -------
    list of dict
        :func:`row` dicts (``algorithm`` e.g. ``"TT eps=0.02"``, ``"N-SVD 1:25"``), by
        method in listing order, sorted by size within a method.
    """
    out: list[dict[str, Any]] = []
    swept = swept_methods(only)
    order = codec.order_names(codec.DEFAULT_ORDER)
    data = np.asarray(btf.data)  # decoded once for all sweeps when lazy
    for i, m in enumerate(swept):
        pts = eps if m.sweep_axis == "tolerance" else ratios
        pts = m.sweep_points if pts is None else pts
        sub = scaled(progress, i / len(swept), (i + 1) / len(swept))
        report(sub, 0.0, f"{m.short} sweep of {btf.name}")
        assert m.sweep is not None
        for s in m.sweep(data, points=pts, progress=scaled(sub, 0.0, 0.6)):
            res = codec.wrap(btf, s.decomposition, settings={
                "method": m.name, **s.settings, "storage": "float16", "order": order,
                **s.stats}, t_decompose=s.t_decompose)
            out.append(row(s.label, res, btf.name))
    rank = {m.name: i for i, m in enumerate(methods.all_methods(listed_only=False))}
    out.sort(key=lambda r: (rank.get(r["method"], len(rank)), r["nbytes"]))
    report(progress, 1.0, f"sweeps of {btf.name} done")
    return out


def swept_methods(only: Sequence[str] | None = None) -> list[methods.Method]:
    """The methods :func:`sweep` runs: every listed one with a sweep, or those named in
    ``only`` (in that order, each once).

    Raises
    ------
    ValueError
        If ``only`` names a method without a sweep (or none at all); the message lists the
        methods that have one.
    """
    swept = [m for m in methods.all_methods() if m.sweep is not None]
    if only is None:
        return swept
    by_name = {m.name: m for m in swept}
    for name in only:
        if name not in by_name:
            raise ValueError(f"{name!r} is not a method with a sweep; choose from "
                             f"{', '.join(by_name)}")
    return [by_name[name] for name in dict.fromkeys(only)]


def machine() -> dict[str, Any]:
    """Where the numbers were measured: CPU, cores, load, Python and library versions."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": cpu, "cpus": os.cpu_count(), "platform": platform.platform(),
        "python": platform.python_version(), "numpy": np.__version__,
        "scipy": scipy.__version__, "ttbtf": __version__,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    try:
        info["load_average"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    try:
        cfg = np.show_config(mode="dicts")
        blas = cfg.get("Build Dependencies", {}).get("blas", {})
        info["blas"] = f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:  # noqa: BLE001 - the BLAS name is a nicety, never a failure
        pass
    return info


def _fmt(v: Any, spec: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return format(v, spec)


def _rule_text(ch: Mapping[str, Any]) -> str:
    """How the N-SVD ranks were chosen, in a few words."""
    if ch.get("rule") == "psnr":
        return f"{ch['psnr_target']:g} dB"
    if ch.get("rule") == "ratio":
        text = f"{ch['fallback_ratio']:g}:1"
        if ch.get("psnr_ratio") is not None:
            text += f" ({ch['psnr_target']:g} dB would be {ch['psnr_ratio']:.1f}:1)"
        return text
    return str(ch.get("rule", "-"))


def to_markdown(results: Sequence[Mapping[str, Any]]) -> str:
    """The Table-1 rows of several materials as one Markdown table, then every row against
    the N-SVD (size, PSNR, T_R speed-up, operations).

    ``results`` are :func:`table1` result dicts.
    """
    head = ("| Material | Algorithm | Space (MB) | Tensor ranks | T_D (s) | T_R (ms) | "
            "Operations | ns / op | GFLOP/s | PSNR (dB) |")
    lines = [head, "|" + "---|" * 10]
    for res in results:
        for r in res["rows"]:
            lines.append(
                f"| {r['material']} | {r['algorithm']} | {r['space_mb']:.4g} | "
                f"{', '.join(str(k) for k in r['ranks'])} | {r['t_decompose_s']:.2f} | "
                f"{r['t_random_ms']:.5f} | {r['ops_per_texel']:,} | "
                f"{_fmt(r['ns_per_op'], '.3f')} | {_fmt(r['gflops'], '.3f')} | "
                f"{_fmt(r['psnr'], '.2f')} |")
    lines += ["", "| Material | N-SVD ranks rule | Algorithm | Size / N-SVD | PSNR gain (dB) | "
              "T_R speed-up | Ops ratio |", "|" + "---|" * 7]
    for res in results:
        rule = _rule_text(res.get("choice", {}))
        for v in res["vs_tucker"]:
            lines.append(f"| {res['material']} | {rule} | {v['algorithm']} | "
                         f"{v['size_ratio']:.3f} | {v['psnr_gain_db']:+.2f} | "
                         f"{v['t_random_speedup']:.1f}x | {v['ops_ratio']:.1f}x |")
    return "\n".join(lines)


def write_csv(path: str | os.PathLike[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """Write :func:`row` dicts as CSV (ranks joined with ``;``); returns the path."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(ROW_FIELDS), extrasaction="ignore",
                           lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (";".join(str(v) for v in r[k]) if k == "ranks" else r.get(k))
                        for k in ROW_FIELDS})
    return path
