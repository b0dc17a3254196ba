"""The time model of bench_scale's ``model`` part: least-squares fits and their tables.

:func:`fit_model` fits the wall times, :func:`fit_own_cores` the CPU times (which the
machine's load hardly moves); :func:`model_table` and :func:`own_cores_table` print them.
See docs/SCALE.md for the model and ``bench_scale.py`` for the measurements.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

__all__ = ["fit_model", "fit_own_cores", "model_table", "own_cores_table"]

def _per_engine(points: list[dict[str, Any]], key: str
                ) -> Iterator[tuple[str, list[dict[str, Any]]]]:
    """Each engine's points that carry ``key``, engine by engine in name order."""
    for engine in sorted({p["engine"] for p in points if key in p}):
        yield engine, [p for p in points if p.get("engine") == engine and key in p]


def _can_fit(a: np.ndarray) -> bool:
    """Whether least squares determines the model's 3 unknowns from the rows of ``a``."""
    return len(a) >= 3 and int(np.linalg.matrix_rank(a)) >= 3


def _not_fitted(pts: list[dict[str, Any]], varying: str) -> dict[str, Any]:
    return {"fitted": False, "points": len(pts), "why": f"needs 3 points varying {varying}"}


def fit_model(points: list[dict[str, Any]], values: float, cores: int) -> dict[str, Any]:
    """Least squares ``T = t0 + (t_chunk chunks + t_value values) / min(workers, cores)``
    per engine, with every point's prediction and relative residual.

    ``t0`` is what does not shrink with more workers (the eigendecompositions between
    passes, the in-core tail, the driver's sums, task start-up); the chunk and value
    terms are the work inside the tasks, shared by the workers as long as each has a
    core. An engine with fewer points than the three unknowns, or whose points do not
    vary both the chunk count and the workers, is reported as not fitted.
    """
    fit: dict[str, Any] = {}
    for engine, pts in _per_engine(points, "seconds"):
        a = np.array([[1.0, p["chunks"] / min(p["workers"], cores),
                       values / min(p["workers"], cores)] for p in pts])
        y = np.array([p["seconds"] for p in pts])
        if not _can_fit(a):
            fit[engine] = _not_fitted(pts, "both chunks and workers")
            continue
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        pred = a @ coef
        rel = (pred - y) / y
        fit[engine] = {"fitted": True, "points": len(pts), "t0_s": float(coef[0]),
                       "t_chunk_s": float(coef[1]), "t_value_ns": float(coef[2] * 1e9),
                       "rms_rel_residual": float(np.sqrt(np.mean(rel ** 2))),
                       "max_rel_residual": float(np.max(np.abs(rel))),
                       "residuals": [{"tile": p["tile"], "chunks": p["chunks"],
                                      "workers": p["workers"], "measured_s": p["seconds"],
                                      "model_s": float(q), "rel": float(r),
                                      "load": p.get("load_before"), "cpu_s": p.get("cpu_s"),
                                      "wall_s": p.get("wall_s")}
                                     for p, q, r in zip(pts, pred, rel, strict=True)]}
    return fit


def fit_own_cores(points: list[dict[str, Any]], values: float, cores: int) -> dict[str, Any]:
    """The model from CPU times, which the machine's load hardly moves: per engine,

    ``work = t_value values + t_chunk chunks + t_task tasks`` (least squares: the CPU time
    the workers share) and ``t0`` = the serial CPU time of the driver (its mean),
    so that on ``workers`` cores of their own
    ``T = t0 + (t_value values + t_chunk chunks + t_task tasks) / min(workers, cores)``.
    Every point's prediction is set against its wall time (``slowdown``: what the load
    and waiting for a straggler added).
    """
    fit: dict[str, Any] = {}
    for engine, pts in _per_engine(points, "work_cpu_s"):
        a = np.array([[values, p["chunks"], p["tasks"]] for p in pts], dtype=float)
        y = np.array([p["work_cpu_s"] for p in pts])
        if not _can_fit(a):
            fit[engine] = _not_fitted(pts, "the chunks and the tasks")
            continue
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        rel = (a @ coef - y) / y
        drv = np.array([p["serial_cpu_s"] for p in pts])
        t0 = float(drv.mean())
        rows = []
        for p, task in zip(pts, a @ coef, strict=True):
            own = t0 + task / min(p["workers"], cores)
            rows.append({"tile": p["tile"], "chunks": p["chunks"], "workers": p["workers"],
                         "tasks": p["tasks"], "work_cpu_s": p["work_cpu_s"],
                         "serial_cpu_s": p["serial_cpu_s"], "model_s": own,
                         "measured_s": p["seconds"], "slowdown": p["seconds"] / own,
                         "load": p.get("load_before")})
        fit[engine] = {"fitted": True, "points": len(pts), "t0_s": t0,
                       "t0_spread_s": [float(drv.min()), float(drv.max())],
                       "t_value_ns": float(coef[0] * 1e9), "t_chunk_ms": float(coef[1] * 1e3),
                       "t_task_ms": float(coef[2] * 1e3),
                       "work_rms_rel_residual": float(np.sqrt(np.mean(rel ** 2))),
                       "work_max_rel_residual": float(np.max(np.abs(rel))), "rows": rows}
    return fit


def _fitted(fit: dict[str, Any], lines: list[str]) -> Any:
    """The fitted engines of ``fit``; a line in ``lines`` for each one that is not."""
    for engine, f in fit.items():
        if f.get("fitted"):
            yield engine, f
        else:
            lines.append(f"{engine}: not fitted ({f.get('why')})")


def own_cores_table(fit: dict[str, Any]) -> str:
    """:func:`fit_own_cores` as text."""
    lines: list[str] = []
    for engine, f in _fitted(fit, lines):
        lo, hi = f["t0_spread_s"]
        lines.append(f"{engine} (CPU times): t0 = {f['t0_s']:.2f} s ({lo:.2f}-{hi:.2f}), t_value = "
                     f"{f['t_value_ns']:.2f} ns, t_chunk = {f['t_chunk_ms']:.1f} ms, t_task = "
                     f"{f['t_task_ms']:.0f} ms; work residuals rms "
                     f"{f['work_rms_rel_residual']:.1%}, max {f['work_max_rel_residual']:.1%}")
        lines.append("  tile  chunks  workers  tasks  work_cpu  serial_cpu  own_cores_s  wall_s"
                     "  slowdown  load")
        for r in f["rows"]:
            lines.append(f"  {r['tile'][0]:4d}  {r['chunks']:6d}  {r['workers']:7d}  "
                         f"{r['tasks']:5d}  {r['work_cpu_s']:8.1f}  {r['serial_cpu_s']:10.1f}  "
                         f"{r['model_s']:11.1f}  {r['measured_s']:6.1f}  {r['slowdown']:8.2f}"
                         f"  {(r['load'] or 0):4.1f}")
    return "\n".join(lines)


def model_table(fit: dict[str, Any]) -> str:
    """The fit as text: constants per engine, then every point against the model."""
    lines: list[str] = []
    for engine, f in _fitted(fit, lines):
        lines.append(f"{engine}: t0 = {f['t0_s']:.2f} s, t_chunk = {f['t_chunk_s'] * 1e3:.1f} ms, "
                     f"t_value = {f['t_value_ns']:.2f} ns; residuals rms "
                     f"{f['rms_rel_residual']:.1%}, max {f['max_rel_residual']:.1%}")
        lines.append("  tile  chunks  workers  load  measured_s  model_s     rel   cpu_s  cores")
        for r in f["residuals"]:
            # cores: the CPU time of the whole contender process (and its workers) over its
            # wall time - how much of the machine the point got on a shared machine
            cpu, wall = r.get("cpu_s"), r.get("wall_s")
            cores = f"{cpu / wall:5.2f}" if cpu and wall else "    -"
            lines.append(f"  {r['tile'][0]:4d}  {r['chunks']:6d}  {r['workers']:7d}  "
                         f"{(r['load'] or 0):4.1f}  {r['measured_s']:10.2f}  {r['model_s']:7.2f}"
                         f"  {r['rel']:+6.1%}  {cpu or 0:6.1f}  {cores}")
    return "\n".join(lines)
