"""Benchmark charts: the three speed/accuracy panels of a sweep, written as PNG and SVG.

Built on :func:`ttbtf_app.charts.speed_accuracy` (the app's chart), so the app and
``ttbtf bench table1`` draw the same thing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ttbtf_app.charts import speed_accuracy

__all__ = ["sweep_figure", "write_sweep_charts"]


def sweep_figure(sweep: Sequence[Mapping[str, Any]], table: Sequence[Mapping[str, Any]] = (),
                 title: str = "") -> Any:
    """A matplotlib Figure: PSNR against size, T_R and T_D (TT and Tucker curves).

    Parameters
    ----------
    sweep
        Sweep points (``ttcore.bench.table1.sweep`` rows).
    table
        The Table-1 rows (N-SVD, TT(1), TT(2)), drawn with their method's curve and ringed.
    title
        Figure title.
    """
    from matplotlib.figure import Figure

    records = [dict(r, id=("sweep", i)) for i, r in enumerate(sweep)]
    marked = [dict(r, id=("table", i)) for i, r in enumerate(table)]
    fig = Figure(figsize=(13, 4), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, x in zip(axes, ("nbytes", "t_random_ms", "t_decompose_s"), strict=True):
        speed_accuracy(ax, records + marked, x=x, highlight=[r["id"] for r in marked])
    if title:
        fig.suptitle(f"{title} (rings: the Table-1 rows N-SVD, TT(1), TT(2))", fontsize=10)
    return fig


def write_sweep_charts(stem: str | Path, sweep: Sequence[Mapping[str, Any]],
                       table: Sequence[Mapping[str, Any]] = (), title: str = "") -> list[Path]:
    """Write :func:`sweep_figure` to ``stem.png`` and ``stem.svg``; returns the two paths."""
    stem = Path(stem)
    fig = sweep_figure(sweep, table, title)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=110)
    fig.savefig(paths[1])
    return paths
