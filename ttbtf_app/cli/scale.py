"""The ``ttbtf`` options and commands that go beyond memory and one machine.

``compress`` on a ``.zarr`` store (or with ``--memory`` / ``--workers`` /
``--scheduler``) runs the streamed TT-SVD or Tucker of :mod:`ttcore.scale`;
``batch`` runs many compressions as independent tasks. Kept apart from
:mod:`ttbtf_app.cli`, which calls in here.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from . import common
from .common import UsageError, shorts

#: ``ttbtf batch --help``'s description.
BATCH_HELP = """\
Compress every INPUT with every --method and --eps (or --ranks) as independent jobs, in this
process or on a dask cluster (--workers, --scheduler). Outputs DIR/<input>-<method>-<eps>.ttbtf
are written atomically; a finished output is skipped when the batch runs again, so an
interrupted batch resumes. A summary table is written as DIR/summary.json and DIR/summary.csv."""


def add_scale_options(p: argparse.ArgumentParser) -> None:
    """``--memory``, ``--workers``, ``--scheduler`` (on ``compress`` and ``batch``)."""
    g = p.add_argument_group("out of core and distributed (the 'scale' extra)")
    g.add_argument("--memory", metavar="SIZE",
                   help="memory budget of a streamed job, e.g. 24MB or 6GB (default: half the "
                   "available memory); a .zarr input, or any input with this option, is "
                   "compressed streamed from a chunked store; a budget that cannot be met is "
                   "refused before any work")
    w = g.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N",
                   help="run the passes (or batch jobs) on a local dask cluster of N worker "
                   "processes")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="run them on a running dask cluster (tcp://HOST:8786)")


def wants_streaming(args: argparse.Namespace) -> bool:
    """Whether ``compress`` should run streamed (a store input or a scale option)."""
    from ttcore.btf.zarrstore import is_store

    spec = getattr(args, "input", None)
    return bool((spec and is_store(spec)) or args.memory or args.workers or args.scheduler)


def can_stream(args: argparse.Namespace) -> bool:
    """Whether an in-memory input that does not fit could be compressed streamed instead: the
    extra is installed and the method and order allow it (whether the plan fits the budget
    :func:`cmd_compress_store` says, with both reasons when it does not)."""
    from ttcore import methods
    from ttcore.scale import available

    return (available("zarr") and methods.streamed(args.method) is not None
            and args.order != "auto")


def _refused(exc: Any, btf: Any, reason: str) -> UsageError:
    """A plan's :class:`~ttcore.scale.BudgetError` as a usage error: its cause first, the
    numbers after it; for a fallback (``reason``: why the in-core job did not fit either)
    the cause says that neither way fits."""
    if not reason:
        return UsageError(str(exc), headline=exc.headline, details=exc.details)
    head = f"{btf.name} does not fit in memory, in core or streamed: streamed it {exc.shortfall}"
    details = [f"in core: {reason}", f"streamed: {exc.headline}", *exc.details]
    return UsageError("; ".join([head, *details]), headline=head, details=details)


def _engine(args: argparse.Namespace, budget: int | None) -> Any:
    from ttcore.scale import make_engine

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    # a worker holds its tasks' arrays (the budget) plus its interpreter and libraries
    per = None if budget is None or args.workers is None else budget + (512 << 20)
    try:
        return make_engine(workers=args.workers, scheduler=args.scheduler,
                           memory_per_worker=per)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _budget(args: argparse.Namespace) -> int | None:
    from ttcore.scale import parse_size

    if args.memory is None:
        return None
    try:
        return parse_size(args.memory)
    except ValueError as exc:
        raise UsageError(f"--memory: {exc}") from None


def _store_for(args: argparse.Namespace, progress: Any, btf: Any = None) -> Any:
    """The input as a store: itself, or one made once in the cache from any BTF source."""
    from ttcore.btf import zarrstore

    spec = args.input
    if spec and zarrstore.is_store(spec):
        cut = [getattr(args, k, None) for k in ("crop", "views", "lights")]
        if any(c is not None for c in cut) or getattr(args, "step", 1) != 1:
            raise UsageError("a .zarr store is compressed whole; --crop, --step, --views "
                                 "and --lights need an in-memory input")
        return zarrstore.open_store(spec)
    if btf is None:
        btf = common.open_input(args, common.scaled(progress, 0.0, 0.5))
    params = {k: getattr(args, k, None) for k in ("size", "crop", "step", "views", "lights")}
    source = spec if spec and Path(spec).exists() else None
    return zarrstore.cached_store(btf, source, params, common.scaled(progress, 0.5, 1.0))


def cmd_compress_store(args: argparse.Namespace, btf: Any = None, reason: str = "") -> int:
    """``ttbtf compress`` streamed: plan, refuse or run, write the .ttbtf atomically.

    ``btf``: the input already opened (an in-core compression that did not fit in memory,
    ``reason`` says why); it is converted to a store in the cache and streamed.
    """
    from ttcore import format as fmt
    from ttcore import methods
    from ttcore.scale import BudgetError
    from ttcore.scale.codec import compress_store

    if args.output is None:
        raise UsageError("compress needs -o OUT.ttbtf")
    out = Path(args.output)
    if not out.parent.is_dir():
        raise UsageError(f"output folder {out.parent} does not exist")
    how = methods.streamed(args.method)
    if how is None:
        raise UsageError(f"--method {args.method} has no streamed version (a .zarr input "
                         f"or --memory/--workers/--scheduler); use "
                         f"{' or '.join(methods.streamed_names())}")
    if args.order == "auto":
        raise UsageError("--order auto is not available streamed; give the order")
    eps, ranks = common._eps_ranks(args)
    budget = _budget(args)
    t0 = time.perf_counter()
    with common._progress(args) as bar:
        engine = _engine(args, budget)
        try:
            from ttcore.btf.zarrstore import Layout
            from ttcore.codec import parse_order

            order = parse_order(args.order)
            assert order != "auto"  # refused above (UsageError)
            local = 0 if engine.distributed else engine.workers
            # an input in memory is planned from the layout its store will have: a budget
            # that cannot be met is refused before the store is made
            store = None if btf is not None else _store_for(args, common.scaled(bar, 0.0, 0.05))
            target = Layout.of(btf) if store is None else store
            try:
                plan = how.plan(target, eps=eps, ranks=ranks, order=order, memory=budget,
                                local_tasks=local)
                plan.check()
            except BudgetError as exc:
                raise _refused(exc, btf, reason) from None
            if not args.json:
                if reason:
                    sys.stderr.write(f"ttbtf: {reason.split(';')[0]}: compressing streamed "
                                     "from a chunked store in the cache instead\n")
                sys.stderr.write(f"ttbtf: plan: {plan.describe()} ({engine.describe()})\n")
            if store is None:
                store = _store_for(args, common.scaled(bar, 0.0, 0.05), btf)
            try:
                c = compress_store(store, args.method, eps, ranks, order, args.storage,
                                   common.scaled(bar, 0.05, 0.98), memory=budget, engine=engine)
            except BudgetError as exc:  # the HOOI part of an eps Tucker, before its passes
                raise _refused(exc, btf, reason) from None
        finally:
            engine.close()
        fmt.save(out, c, progress=bar)
    obj = c.summary()
    obj.update(output=str(out), file_bytes=out.stat().st_size, plan=plan.to_dict(),
               store=str(store.path), seconds=time.perf_counter() - t0)
    common._emit(args, obj, lambda: common._describe(c, {"wrote": f"{out} ({obj['file_bytes']:,} "
                                                             "bytes)"}))
    return 0


def add_batch(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``batch`` subcommand."""
    from ttcore import methods

    p = sub.add_parser("batch", parents=[common], help="compress many BTFs or settings",
                       description=BATCH_HELP)
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="BTF files or folders, .zarr stores, or built-in material names")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    first = methods.default().name
    p.add_argument("--method", default=first, metavar="M[,M]",
                   help=f"methods, comma-separated ({', '.join(methods.names())}; default "
                   f"{first})")
    p.add_argument("--eps", metavar="E[,E]", help="tolerances, comma-separated "
                   f"(default {methods.DEFAULT_EPS:g})")
    p.add_argument("--ranks", metavar="R,...", help="ranks instead of --eps (one setting)")
    p.add_argument("--size", type=int, metavar="N", help="texels a side of built-in materials")
    p.add_argument("--order", metavar="x,y,c,v,l",
                   help=f"{shorts(lambda m: m.order_sensitive)} mode order")
    p.add_argument("--storage", choices=("float16", "float32"), default="float16",
                   help="coefficient dtype (default float16)")
    add_scale_options(p)
    p.set_defaults(func=cmd_batch)


def _floats(text: str | None, what: str) -> list[float | None]:

    if text is None:
        return [None]
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"{what} must be comma-separated numbers, got {text!r}") from None


def cmd_batch(args: argparse.Namespace) -> int:
    """``ttbtf batch``: the grid of jobs, resumable, with a summary table."""
    from ttcore import methods
    from ttcore.scale.batch import make_jobs, run_batch, write_summary

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out} exists and is not a folder")
    names = [m.strip() for m in args.method.split(",") if m.strip()]
    for m in names:
        if m not in methods.names():
            raise UsageError(f"unknown method {m!r}; the methods are "
                                 f"{', '.join(methods.names())}")
    if args.eps is not None and args.ranks is not None:
        raise UsageError("give --eps or --ranks, not both")
    eps = _floats(args.eps, "--eps")
    ranks: list[Any] = [None]
    if args.ranks is not None:
        r = common._ints(args.ranks, "--ranks")
        ranks = [r[0] if len(r) == 1 else r]
    for spec in args.inputs:
        common.check_input(spec)
    budget = _budget(args)
    try:
        jobs = make_jobs(args.inputs, out, names, eps, ranks, size=args.size, order=args.order,
                         storage=args.storage, memory=budget)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    engine = _engine(args, budget)
    try:
        with common._progress(args) as bar:
            rows = run_batch(jobs, engine, bar)
    finally:
        engine.close()
    jpath, cpath = write_summary(rows, out)
    wall = time.perf_counter() - t0
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed")}
    obj = {"jobs": rows, "summary_json": str(jpath), "summary_csv": str(cpath),
           "wall_s": wall, "engine": engine.describe(), **counts}

    def text() -> str:
        lines = [f"{'job':<44} {'status':<8} {'ranks':<18} {'error':>9} {'ratio':>8} {'s':>7}"]
        for r in rows:
            rk = "x".join(map(str, r.get("result_ranks") or [])) or "-"
            err = r.get("relative_error")
            ratio = r.get("compression_ratio")
            sec = r.get("seconds")
            lines.append(f"{Path(r['output']).name:<44.44} {r['status']:<8} {rk:<18.18} "
                         f"{'-' if err is None else f'{err:.4g}':>9} "
                         f"{'-' if ratio is None else f'{ratio:.1f}':>8} "
                         f"{'-' if sec is None else f'{sec:.1f}':>7}")
            if r["status"] == "failed":
                lines.append(f"  {r['error']}")
        lines.append(f"{counts['done']} done, {counts['skipped']} skipped (already there), "
                     f"{counts['failed']} failed in {wall:.1f} s ({engine.describe()}); "
                     f"summary: {jpath}, {cpath}")
        return "\n".join(lines)

    common._emit(args, obj, text)
    return 1 if counts["failed"] else 0
