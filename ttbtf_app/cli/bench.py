"""``ttbtf compare`` (the paper's Table 1 on one BTF) and ``ttbtf bench`` (quick, table1)."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import ttcore
import ttcore.methods
from ttcore.methods import DEFAULT_EPS

from . import common
from .common import (
    EPILOG_INPUT,
    UsageError,
    _add_input,
    _crop,
    _emit,
    _finite,
    _fmt,
    _ints,
    _progress,
    _selection,
    _shape,
    check_input,
    log,
    scaled,
    shorts,
)


def _row(label: str, c: Any) -> dict[str, Any]:
    from ttcore.bench.table1 import row

    return row(label, c)


def table_text(rows: Sequence[dict[str, Any]]) -> str:
    """The paper's Table 1 layout, one line per row."""
    head = (f"{'Algorithm':<9} {'Space (MB)':>10}  {'Tensor ranks':<22} {'T_D (s)':>8} "
            f"{'T_R (ms)':>9} {'Operations':>11} {'PSNR (dB)':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        ranks = ", ".join(str(k) for k in r["ranks"])
        lines.append(f"{r['algorithm']:<9} {r['space_mb']:>10.3f}  {ranks:<22} "
                     f"{r['t_decompose_s']:>8.3f} {r['t_random_ms']:>9.5f} "
                     f"{r['ops_per_texel']:>11,} {_fmt(r['psnr'], '.3f'):>9}")
    return "\n".join(lines)


def cmd_compare(args: argparse.Namespace) -> int:
    from ttcore import codec
    from ttcore.bench.table1 import matched_rows, versus_tucker

    ranks: Sequence[int] | None = (None if args.tucker_ranks is None
                                   else _ints(args.tucker_ranks, "--tucker-ranks", 5))
    eps = args.tucker_eps
    t0 = time.perf_counter()
    with _progress(args) as bar:
        btf = common.open_input(args, bar)
        if ranks is None and eps is None:
            if args.tucker_psnr is not None:
                ranks = codec.tucker_ranks_for_psnr(btf, args.tucker_psnr, progress=bar)
            else:
                ranks = codec.tucker_ranks_for_ratio(btf, args.tucker_ratio)
        ref = codec.compress(btf, ttcore.methods.baseline().name, eps=eps, ranks=ranks,
                             progress=bar)
        rows, _ = matched_rows(btf, ref, bar, order=args.order)
    vs = versus_tucker(rows)
    obj = {"btf": {"name": btf.name, "shape": list(btf.shape), "encoding": btf.encoding},
           "rows": rows, "vs_tucker": vs, "seconds": time.perf_counter() - t0}

    def text() -> str:
        out = [f"{btf.name}: {_shape(btf.shape)} ({btf.encoding}); MB = 2^20 bytes of 16-bit "
               "coefficients; T_R per texel (3 colours), 1000 random texels in one batch",
               table_text(rows), ""]
        for v in vs:
            out.append(f"{v['algorithm']} vs {rows[0]['algorithm']}: size "
                       f"x{v['size_ratio']:.3f}, PSNR "
                       f"{v['psnr_gain_db']:+.2f} dB, T_R {v['t_random_speedup']:.1f}x faster, "
                       f"{v['ops_ratio']:.1f}x fewer operations")
        return "\n".join(out)

    _emit(args, obj, text)
    return 0


def bench_quick(args: argparse.Namespace) -> dict[str, Any]:
    """The default method (TT) and the baseline (Tucker) at the same eps: time, size, speed."""
    from ttcore import codec

    eps = args.eps if args.eps is not None else DEFAULT_EPS
    first, base = ttcore.methods.default(), ttcore.methods.baseline()
    with _progress(args) as bar:
        btf = common.open_input(args, bar)
        a = codec.compress(btf, first.name, eps=eps, progress=bar)
        b = codec.compress(btf, base.name, eps=eps, progress=bar)
    rows = [_row(first.short, a), _row(base.short, b)]
    over = f"{base.name}_over_{first.name}"
    return {"suite": "quick", "eps": eps,
            "btf": {"name": btf.name, "shape": list(btf.shape)}, "rows": rows,
            "ratios": {f"t_random_{over}": b.metrics["t_random_ms"]
                       / max(a.metrics["t_random_ms"], 1e-12),
                       f"t_decompose_{over}": b.metrics["t_decompose_s"]
                       / max(a.metrics["t_decompose_s"], 1e-12),
                       f"nbytes_{over}": b.metrics["nbytes"] / a.metrics["nbytes"]},
            "machine": _machine()}


def _machine() -> dict[str, Any]:
    from ttcore.bench.table1 import machine

    return machine()


def bench_table1(args: argparse.Namespace) -> dict[str, Any]:
    """The paper's Table 1 for each material, sweeps, charts; files written to ``--out``."""
    import ttcore.btf as tb
    from ttcore.bench import table1 as t1
    from ttcore.format import jsonable

    names = [args.input] if args.input is not None else (
        [n.strip() for n in args.materials.split(",") if n.strip()] if args.materials
        else tb.materials())
    out = Path(args.out) if args.out else None
    earlier = _earlier_rows(args.rows_from) if args.rows_from else {}
    for name in names:                  # before any work: the rows must be of this run's shape
        planned = _planned(args, name) if earlier else None
        if planned is not None and planned[0] in earlier:
            _same_shape(args, planned[0], earlier[planned[0]]["shape"], planned[1])
    if out is not None and args.charts and args.sweep:
        from ttbtf_app._extras import install_hint

        hint = install_hint("charts", "the sweep charts")
        if hint is not None:
            raise UsageError(f"{hint} (or --no-charts for CSV and JSON only)")
    eps = None if args.sweep_eps is None else [float(e) for e in args.sweep_eps.split(",")]
    if eps is not None and not all(0 < e < 1 for e in eps):
        raise UsageError(f"--sweep-eps values must lie in (0, 1), got {args.sweep_eps!r}")
    ratios = (None if args.sweep_ratios is None
              else [float(k) for k in args.sweep_ratios.split(",") if k.strip()])
    if ratios is not None and not all(k > 1 for k in ratios):
        raise UsageError(f"--sweep-ratios values must exceed 1, got {args.sweep_ratios!r}")
    only = _sweep_methods(args.sweep_methods)
    command = "ttbtf " + " ".join(sys.argv[1:] if args.argv is None else args.argv)
    paper = args.tucker_ranks == "paper"
    ranks = (None if args.tucker_ranks is None or paper
             else _ints(args.tucker_ranks, "--tucker-ranks", 5))
    keep = Path(args.keep) if args.keep else None
    for name in names:
        check_input(name)
    for folder in (f for f in (out, keep) if f is not None):  # every input checked: now these
        folder.mkdir(parents=True, exist_ok=True)
    results, sweeps = [], {}
    t0 = time.perf_counter()
    with _progress(args) as bar:
        for k, name in enumerate(names):
            sub = scaled(bar, k / len(names), (k + 1) / len(names))
            one = argparse.Namespace(**vars(args))
            one.input = name
            btf = common.open_input(one, scaled(sub, 0.0, 0.05))
            res = earlier.get(btf.name)
            if res is not None:
                _same_shape(args, btf.name, res["shape"], btf.shape)
                res = dict(res, rows_from=str(args.rows_from))
                log.info("table1 %s: rows taken from %s", btf.name, args.rows_from)
            else:
                res, kept = t1.table1(btf, _paper_ranks(btf) if paper else ranks,
                                      progress=scaled(sub, 0.05, 0.6 if args.sweep else 1.0),
                                      psnr=args.tucker_psnr, min_ratio=args.min_ratio,
                                      fallback_ratio=args.tucker_ratio)
                _keep(keep, res, kept)
            results.append(res)
            if args.sweep:
                sweeps[btf.name] = t1.sweep(btf, eps, ratios, progress=scaled(sub, 0.6, 1.0),
                                            only=only)
            log.info("table1 %s done in %.1f s", btf.name, res["seconds"])
            if out is not None:         # a long run keeps what it has measured so far
                (out / "table1.partial.json").write_text(json.dumps(jsonable(
                    {"command": command, "results": results, "sweeps": sweeps}),
                    allow_nan=False) + "\n", encoding="utf-8")
    obj: dict[str, Any] = {
        "suite": "table1", "command": command, "materials": [r["material"] for r in results],
        "shape": results[0]["shape"] if results else None, "results": results,
        "sweeps": sweeps, "machine": _machine(), "seconds": time.perf_counter() - t0}
    obj["markdown"] = t1.to_markdown(results)
    if out is not None:
        files = [t1.write_csv(out / "table1.csv", [r for res in results for r in res["rows"]])]
        (out / "table1.md").write_text(obj["markdown"] + "\n", encoding="utf-8")
        files.append(out / "table1.md")
        for name, pts in sweeps.items():
            files.append(t1.write_csv(out / f"sweep_{name}.csv", pts))
        (out / "table1.json").write_text(json.dumps(jsonable(obj), indent=1,
                                                    allow_nan=False) + "\n", encoding="utf-8")
        files.append(out / "table1.json")
        (out / "table1.partial.json").unlink(missing_ok=True)
        if args.charts and sweeps:
            from ttbtf_app.charts import write_sweep_charts

            for res in results:
                files += write_sweep_charts(out / f"sweep_{res['material']}",
                                            sweeps.get(res["material"], []), res["rows"],
                                            title=f"{res['material']} "
                                            f"{_shape(res['shape'])}")
        obj["files"] = [str(f) for f in files]
    return obj


def _paper_ranks(btf: Any) -> tuple[int, ...]:
    """The seed paper's N-SVD ranks for a built-in material's UBO2003 analogue (Table 1),
    the texel ranks scaled to the material's size and the direction ranks capped."""
    from ttcore.btf.synthetic.calibration import analogue

    if (btf.provenance or {}).get("generator") != "ttcore.btf.synthetic":
        raise UsageError(f"--tucker-ranks paper: {btf.name} is not a built-in material (the "
                         "paper's ranks are known only for their UBO2003 analogues)")
    x, y, c, v, li = analogue(btf.name).ranks
    sx, sy = (max(1, round(r * n / 256)) for r, n in ((x, btf.shape[0]), (y, btf.shape[1])))
    return sx, sy, min(c, btf.shape[2]), min(v, btf.shape[3]), min(li, btf.shape[4])


def _keep(folder: Path | None, res: dict[str, Any], kept: Sequence[Any]) -> None:
    """Save a material's Table-1 decompositions as ``<material>_<row>.ttbtf`` in ``folder``."""
    if folder is None:
        return
    import ttcore.format

    for row, compressed in zip(res["rows"], kept, strict=True):
        label = re.sub(r"[^a-z0-9]+", "", row["algorithm"].lower())
        ttcore.format.save(folder / f"{res['material']}_{label}.ttbtf", compressed)


def _same_shape(args: argparse.Namespace, name: str, earlier: Sequence[int],
                now: Sequence[int]) -> None:
    if list(earlier) != list(now):
        raise UsageError(
            f"--rows-from {args.rows_from}: the rows of {name} were measured at "
            f"{_shape(earlier)}, this run is {_shape(now)}; use the same --size (and cuts), "
            "or leave --rows-from out to measure them")


def _planned(args: argparse.Namespace, spec: str) -> tuple[str, tuple[int, ...]] | None:
    """(name, shape) that ``open_input`` would give for ``spec``, without loading it: built-in
    materials by arithmetic, files from one texel of each image (no cache); ``None`` for what
    ``open_input`` will refuse anyway."""
    import ttcore.btf as tb

    x, y = _crop(args.crop)
    views, lights = _selection(args.views, "--views"), _selection(args.lights, "--lights")
    step = args.step if args.step and args.step > 0 else 1
    if os.path.exists(spec):
        probe = tb.load(spec, crop=(0, 0, 1, 1), cache=False)
        w, h = (int(v) for v in probe.provenance.get("image_size", probe.shape[:2]))
        name, (_, _, c, nv, nl) = probe.name, probe.shape
    else:
        name = spec.split(":", 1)[1] if spec.startswith("synthetic:") else spec
        if name not in tb.materials():
            return None
        import inspect

        w = h = args.size or int(inspect.signature(tb.synthetic).parameters["size"].default)
        c, nv, nl = 3, 81, 81

    def count(n: int, sel: slice | list[int] | None, stride: int = 1) -> int:
        if isinstance(sel, list):
            return len(sel[::stride])
        return len(range(n)[sel if sel is not None else slice(None)][::stride])

    return name, (count(w, x, step), count(h, y, step), c, count(nv, views),
                  count(nl, lights))


def _earlier_rows(path: str) -> dict[str, dict[str, Any]]:
    """Table-1 results by material from an earlier run's ``table1.json`` (or partial file)."""
    p = Path(path)
    if p.is_dir():
        p = p / "table1.json"
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
        found = {str(r["material"]): r for r in obj["results"]
                 if {"shape", "rows", "vs_tucker"} <= set(r)}
    except FileNotFoundError:
        raise UsageError(f"--rows-from {path}: no such file; give the table1.json (or the "
                         "--out folder) of an earlier 'ttbtf bench table1' run") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--rows-from {path}: not the table1.json of a 'ttbtf bench table1' "
                         f"run ({exc.__class__.__name__}: {exc})") from None
    return found


def _swept_names() -> list[str]:
    return [m.name for m in ttcore.methods.all_methods() if m.sweep is not None]


def _sweep_methods(spec: str | None) -> list[str] | None:
    """``--sweep-methods`` as method names (None: all), each checked before any work."""
    from ttcore.bench.table1 import swept_methods

    if spec is None:
        return None
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if not names:
        raise UsageError(f"--sweep-methods: no method named; choose from "
                         f"{', '.join(_swept_names())}")
    try:
        swept_methods(names)
    except ValueError as e:
        raise UsageError(f"--sweep-methods: {e}") from None
    return names


def _table1_text(obj: dict[str, Any]) -> str:
    m = obj["machine"]
    out = [f"bench table1: {', '.join(obj['materials'])} at {_shape(obj['shape'] or [])}; "
           "MB = 2^20 bytes of 16-bit coefficients; T_R per texel (3 colours), 1000 random "
           "texels in one batch", "", obj["markdown"], "",
           f"command: {obj['command']}",
           f"machine: {m['cpu']}, {m['cpus']} cpus, load {m.get('load_average')}, "
           f"{m['platform']}; python {m['python']}, numpy {m['numpy']} ({m.get('blas', '?')}), "
           f"scipy {m['scipy']}, ttbtf {m['ttbtf']}"]
    if obj.get("files"):
        out.append("wrote " + ", ".join(obj["files"]))
    return "\n".join(out)


def _table1_rows() -> str:
    """Table 1's rows in words: ``N-SVD, TT(1), TT(2), ...`` (the baseline, then each method
    with a match)."""
    rivals = [m.table_name for m in ttcore.methods.all_methods() if m.match is not None]
    return ", ".join([ttcore.methods.baseline().table_name,
                      *(f"{r}({k})" for r in rivals for k in (1, 2))])


def _quick_help() -> str:
    return (f"{ttcore.methods.default().short} vs {ttcore.methods.baseline().short} at the "
            "same eps on one BTF (seconds)")


def _table1_help() -> str:
    return (f"the paper's Table 1 ({_table1_rows()}) for each material (or INPUT), with "
            f"{shorts(lambda m: m.sweep is not None)} sweeps and charts in --out (full size by "
            "default: hours; --size 32 takes minutes)")


#: ``ttbtf bench SUITE``: name -> (runner returning a JSON-able dict, its help text: made
#: when the parser is, from the methods registered by then).
BENCH_SUITES: dict[str, tuple[Callable[[argparse.Namespace], dict[str, Any]],
                              Callable[[], str]]] = {
    "quick": (bench_quick, _quick_help),
    "table1": (bench_table1, _table1_help),
}


def cmd_bench(args: argparse.Namespace) -> int:
    runner, _ = BENCH_SUITES[args.suite]
    obj = runner(args)

    def text() -> str:
        if obj["suite"] == "table1":
            return _table1_text(obj)
        out = [f"bench {obj['suite']}: {obj['btf']['name']} {_shape(obj['btf']['shape'])}, "
               f"eps {obj.get('eps')}", table_text(obj["rows"]), ""]
        out += [f"{k}: {v:.3g}" for k, v in obj.get("ratios", {}).items()]
        m = obj["machine"]
        out.append(f"machine: {m['cpus']} cpus, {m['platform']}, numpy {m['numpy']}")
        return "\n".join(out)

    _emit(args, obj, text)
    return 0



def versus() -> str:
    """What ``compare`` compares, from the registry: ``"TT and PCA vs Tucker"``."""
    rivals = [m.short for m in ttcore.methods.all_methods() if m.match is not None]
    return f"{' and '.join(rivals)} vs {ttcore.methods.baseline().short}"


def add_compare(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``compare`` subcommand."""
    base = ttcore.methods.baseline()
    rivals = [m.short for m in ttcore.methods.all_methods() if m.match is not None]
    p = sub.add_parser("compare", parents=[common], help=f"{versus()} on one BTF",
                       description=f"Compress with {base.short} ({base.table_name}: HOSVD + 3 "
                       "HOOI iterations), then find the paper's two rows for "
                       f"{', '.join(rivals)}: (1) the smallest result with at least "
                       f"{base.short}'s PSNR and (2) the best-PSNR result no larger than "
                       f"{base.short}, and print them as the paper's Table 1.",
                       epilog=EPILOG_INPUT)
    _add_input(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--tucker-ratio", type=_finite, default=25.0, metavar="K",
                   help=f"{base.short} ranks of the paper's shape (R,R,3,r,r) for a K:1 "
                   "compression ratio against 8-bit data (default 25, about the paper's "
                   f"{base.table_name} rows)")
    g.add_argument("--tucker-psnr", type=_finite, metavar="DB",
                   help=f"paper-shaped {base.short} ranks for at least this PSNR instead "
                   "(slower: bounds from every mode's spectrum)")
    g.add_argument("--tucker-eps", type=_finite, metavar="E",
                   help=f"{base.short} tolerance instead (ranks chosen by truncated HOSVD)")
    g.add_argument("--tucker-ranks", metavar="R,R,3,r,r", help=f"{base.short} ranks instead")
    p.add_argument("--order", metavar="x,y,c,v,l|auto",
                   help=f"{shorts(lambda m: m.order_sensitive)} mode order (default "
                   "x,y,c,v,l)")
    p.set_defaults(func=cmd_compare)


def add_bench(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``bench`` subcommand."""
    p = sub.add_parser("bench", parents=[common], help="benchmarks",
                       description="Benchmarks. SUITE: " + "; ".join(
                           f"{k}: {v[1]()}" for k, v in BENCH_SUITES.items()),
                       epilog=EPILOG_INPUT)
    p.add_argument("suite", nargs="?", default="quick", choices=sorted(BENCH_SUITES),
                   metavar="SUITE", help="which benchmark (default quick)")
    _add_input(p)
    p.add_argument("--eps", type=_finite, metavar="E", help="quick: tolerance for both methods")
    t = p.add_argument_group("table1")
    t.add_argument("--materials", metavar="A,B", help="materials to run (default: all six; "
                   "INPUT runs just that one)")
    t.add_argument("--out", metavar="DIR", help="write table1.md/.csv/.json, sweep CSVs and "
                   "charts (PNG, SVG) here")
    base = ttcore.methods.baseline()
    t.add_argument("--tucker-psnr", type=_finite, default=30.0, metavar="DB",
                   help=f"{base.table_name} ranks of the paper's shape for about this PSNR "
                   "(default 30) ...")
    t.add_argument("--min-ratio", type=_finite, default=10.0, metavar="K",
                   help="... when they compress at least K:1 vs 8-bit data (default 10), ...")
    t.add_argument("--tucker-ratio", type=_finite, default=25.0, metavar="K",
                   help="... else the largest paper-shaped ranks within K:1 (default 25)")
    t.add_argument("--tucker-ranks", metavar="R,R,3,r,r", help=f"{base.table_name} ranks "
                   "instead; 'paper': the paper's ranks for each built-in material's UBO2003 "
                   "analogue")
    t.add_argument("--keep", metavar="DIR", help="save each material's decompositions here "
                   "(<material>_nsvd.ttbtf, _tt1, _tt2) so a row can be re-timed later")
    t.add_argument("--rows-from", metavar="FILE", help="take the table rows of materials "
                   "found in this earlier run's table1.json (or --out folder) instead of "
                   "measuring them again; sweeps and charts still run")
    t.add_argument("--no-sweep", dest="sweep", action="store_false",
                   help=f"only the table, no {shorts(lambda m: m.sweep is not None)} sweeps")
    t.add_argument("--sweep-methods", metavar="M,M", help="sweep only these methods (default: "
                   f"all with a sweep: {', '.join(_swept_names())})")
    t.add_argument("--no-charts", dest="charts", action="store_false",
                   help="no PNG/SVG charts (CSV and JSON still written)")
    for axis, flag, metavar in (("tolerance", "--sweep-eps", "E,E"),
                                ("ratio", "--sweep-ratios", "K,K")):
        swept = [m for m in ttcore.methods.all_methods()
                 if m.sweep is not None and m.sweep_axis == axis]
        what = "; ".join(f"{m.short}: default {','.join(f'{v:g}' for v in m.sweep_points)}"
                         for m in swept)
        t.add_argument(flag, metavar=metavar, help=f"{axis} points of the sweeps ({what})")
    p.set_defaults(func=cmd_bench, argv=None)
