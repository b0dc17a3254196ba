"""Many compressions as independent tasks: materials times settings, resumable.

A batch is a grid of :class:`Job` s (inputs x methods x tolerances or ranks).
Every job loads its input, compresses it and writes its ``.ttbtf`` atomically
(:func:`ttcore.format.save`), so an interrupted batch leaves finished outputs
complete and nothing half-written; running the batch again skips every output
that is already there and valid. The jobs run in this process one after the
other, or as dask.distributed tasks (one task per job; the output folder must
then be shared by the workers). The summary table (one row per job) is written
as ``summary.json`` and ``summary.csv`` beside the outputs.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .. import methods as registry
from .._atomic import atomic_open
from ..methods import DEFAULT_EPS
from ..progress import ProgressCallback, report
from .engine import Engine, LocalEngine

__all__ = ["Job", "SUMMARY_COLUMNS", "make_jobs", "run_batch", "run_job", "write_summary"]

log = logging.getLogger(__name__)

#: Columns of ``summary.csv`` (``summary.json`` holds the same rows).
SUMMARY_COLUMNS = ("input", "method", "eps", "ranks", "status", "output", "shape",
                   "result_ranks", "relative_error", "psnr", "nbytes", "compression_ratio",
                   "t_decompose_s", "seconds", "error")


@dataclass(frozen=True)
class Job:
    """One compression of a batch.

    Attributes
    ----------
    input
        A BTF path (any source :func:`ttcore.btf.load` reads, or a ``.zarr`` store,
        compressed streamed) or a built-in material name.
    method, eps, ranks, order, storage, iters
        As :func:`ttcore.codec.compress`.
    size
        Texels a side for a built-in material.
    output
        The ``.ttbtf`` path.
    memory
        Budget of a streamed job (a store input).
    """

    input: str
    method: str
    eps: float | None
    ranks: Any
    output: str
    size: int | None = None
    order: str | None = None
    storage: str = "float16"
    iters: int = 3
    memory: str | int | None = None


def _stem(spec: str, size: int | None) -> str:
    p = Path(spec)
    stem = p.stem if p.exists() else spec.removeprefix("synthetic:")
    return f"{stem}-{size}" if size is not None and not p.exists() else stem


def _setting(eps: float | None, ranks: Any) -> str:
    if ranks is not None:
        return "r" + "x".join(str(r) for r in (ranks if isinstance(ranks, (list, tuple))
                                               else [ranks]))
    return f"eps{eps:g}"


def make_jobs(inputs: Sequence[str], out_dir: str | os.PathLike[str],
              methods: Sequence[str] | None = None, eps: Sequence[float | None] = (None,),
              ranks: Sequence[Any] = (None,), **common: Any) -> list[Job]:
    """The grid ``inputs x methods x eps x ranks`` as jobs writing into ``out_dir``.

    ``common`` are the other :class:`Job` fields (``size``, ``order``, ``storage``,
    ``iters``, ``memory``); ``methods`` ``None``: the default method. Output names:
    ``<input>-<method>-<eps or ranks>.ttbtf``.
    """
    methods = (registry.default().name,) if methods is None else methods
    out = Path(out_dir)
    jobs = []
    for spec in inputs:
        for method in methods:
            for e in eps:
                for r in ranks:
                    e2 = e if (e is not None or r is not None) else None
                    name = f"{_stem(spec, common.get('size'))}-{method}-" \
                           f"{_setting(e2 if e2 is not None else DEFAULT_EPS, r)}.ttbtf"
                    jobs.append(Job(spec, method, e2, r, str(out / name), **common))
    names = [j.output for j in jobs]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"two jobs would write the same output: {', '.join(dup[:3])}; give "
                         "inputs with distinct names")
    return jobs


def _row(job: Job, status: str, c: Any = None, error: str = "") -> dict[str, Any]:
    row: dict[str, Any] = {"input": job.input, "method": job.method, "eps": job.eps,
                           "ranks": job.ranks, "status": status, "output": job.output,
                           "error": error}
    if c is not None:
        m = c.metrics
        row.update(shape=list(c.shape), result_ranks=list(c.ranks),
                   relative_error=m.get("relative_error"), psnr=m.get("psnr"),
                   nbytes=m.get("nbytes"), compression_ratio=m.get("compression_ratio"),
                   t_decompose_s=m.get("t_decompose_s"), seconds=m.get("seconds"))
    return row


def _finished(job: Job) -> Any:
    """The existing, valid output of ``job`` (loaded), or ``None``."""
    from ..format import FormatError, load

    p = Path(job.output)
    if not p.is_file():
        return None
    try:
        return load(p)
    except (FormatError, OSError) as exc:
        log.warning("%s exists but is unusable (%s): compressing again", p, exc)
        return None


def run_job(job: Job) -> dict[str, Any]:
    """Load, compress and save one job (runs on a dask worker too); its summary row."""
    from .. import btf as tb
    from ..codec import compress
    from ..format import save
    from .codec import compress_store

    t0 = time.perf_counter()
    p = Path(job.input)
    if p.exists() and tb.zarrstore.is_store(p):
        c = compress_store(str(p), job.method, job.eps, job.ranks, job.order, job.storage,
                           memory=job.memory, iters=job.iters)
    else:
        if p.exists():
            btf = tb.load(p)
        else:
            name = job.input.removeprefix("synthetic:")
            btf = (tb.synthetic(name) if job.size is None
                   else tb.synthetic(name, size=job.size))
        options = {"iters": job.iters} if "iters" in registry.get(job.method).options else {}
        c = compress(btf, job.method, eps=job.eps, ranks=job.ranks, order=job.order,
                     storage=job.storage, **options)  # type: ignore[arg-type]
    save(job.output, c)
    row = _row(job, "done", c)
    row["seconds"] = time.perf_counter() - t0
    return row


def run_batch(jobs: Sequence[Job], engine: Engine | None = None,
              progress: ProgressCallback | None = None, *,
              keep_going: bool = True) -> list[dict[str, Any]]:
    """Run the jobs whose outputs are missing; one summary row per job, in job order.

    Parameters
    ----------
    jobs
        From :func:`make_jobs`.
    engine
        Where the jobs run (default: this process, one after the other).
    progress
        ``progress(fraction, message)`` after every job; may cancel (finished
        outputs stay, the others are not started).
    keep_going
        Record a failed job in its row (``status`` ``"failed"``) and go on;
        otherwise the first failure propagates.
    """
    eng = engine or LocalEngine()
    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    todo = []
    for i, job in enumerate(jobs):
        Path(job.output).parent.mkdir(parents=True, exist_ok=True)
        done = _finished(job)
        if done is not None:
            rows[i] = _row(job, "skipped", done)
        else:
            todo.append(i)
    log.info("batch: %d jobs, %d already done, %d to run %s", len(jobs), len(jobs) - len(todo),
             len(todo), eng.describe())
    report(progress, 0.0, f"batch: {len(jobs) - len(todo)} of {len(jobs)} already done")

    def put(k: int, row: dict[str, Any]) -> None:
        rows[todo[k]] = row

    task = run_job if not keep_going else _run_job_safely
    if todo:
        eng.run(task, [(jobs[i],) for i in todo], put, progress, "batch")
    out = [r for r in rows if r is not None]
    return out


def _run_job_safely(job: Job) -> dict[str, Any]:
    """:func:`run_job`, a failure recorded in the row (a bad input does not stop the batch)."""
    try:
        return run_job(job)
    except Exception as exc:  # noqa: BLE001 - reported per job in the summary
        log.warning("job %s failed: %s", job.output, exc)
        return _row(job, "failed", error=f"{type(exc).__name__}: {exc}")


def _cell(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (list, tuple)):
        return "x".join(str(x) for x in v)
    return "" if v is None else v


def write_summary(rows: Sequence[dict[str, Any]], out_dir: str | os.PathLike[str]
                  ) -> tuple[Path, Path]:
    """``summary.json`` and ``summary.csv`` in ``out_dir`` (each written atomically)."""
    out = Path(out_dir)
    jpath, cpath = out / "summary.json", out / "summary.csv"
    clean = [{k: (_cell(v) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    with atomic_open(jpath, "w") as fh:
        json.dump({"jobs": clean}, fh, indent=1)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SUMMARY_COLUMNS), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(r.get(k)) for k in SUMMARY_COLUMNS})
    with atomic_open(cpath, "w") as fh:
        fh.write(buf.getvalue())
    return jpath, cpath


def describe(job: Job) -> dict[str, Any]:
    """A job as a dict (for logs and ``--json``)."""
    return asdict(job)
