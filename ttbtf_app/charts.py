"""Charts of compression results, drawn with matplotlib on a given Axes (no Qt import).

Shared by the desktop app and the command-line benchmarks. Each function takes an
``Axes`` and a list of result records: dicts with at least ``method`` and the metric
keys of ``ttcore.codec.CompressedBTF.metrics`` (``psnr``, ``nbytes``, ``t_random_ms``,
``t_decompose_s``), plus ``ranks`` and ``label`` where available.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.textpath import TextPath
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

__all__ = ["RESULT_COLOURS", "SPEED_AXES", "method_style", "psnr_label", "rank_profile",
           "result_colour", "result_name", "save_figure", "speed_accuracy", "sweep_figure",
           "unique_names", "write_sweep_charts"]

#: The style of a method the registry does not know (an old file, another version).
_OTHER = {"color": "#555555", "marker": "^", "name": "other"}

#: x axes of :func:`speed_accuracy`: key -> (axis label, log scale)
SPEED_AXES: dict[str, tuple[str, bool]] = {
    "nbytes": ("compressed size (bytes)", True),
    "t_random_ms": ("T_R: random access per texel (ms)", True),
    "t_decompose_s": ("T_D: decomposition time (s)", True),
}

Record = Mapping[str, Any]


def method_style(method: str) -> dict[str, Any]:
    """Colour, marker and legend name of a method, from the registry (:mod:`ttcore.methods`)."""
    from ttcore import methods

    try:
        m = methods.get(str(method))
    except ValueError:
        return dict(_OTHER, name=str(method) or _OTHER["name"])
    return {"color": m.colour, "marker": m.marker, "name": m.label}


def _bytes_label(v: float, _pos: Any = None) -> str:
    """A tick label for a byte count: 500 B, 20 kB, 1.5 MB, 2 GB (powers of 1000)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if v >= scale:
            return f"{v / scale:.3g} {unit}"
    return f"{v:.3g} B"


def _finite(v: Any) -> bool:
    try:
        return v is not None and bool(np.isfinite(float(v)))
    except (TypeError, ValueError):
        return False


def psnr_label(results: Sequence[Record], lines: int = 1) -> str:
    """The PSNR axis label, stating the peak the records' PSNRs use (``peak_kind``: 255 for
    8-bit data, the data maximum for HDR data), or that they differ; ``lines=2`` puts the
    peak on a line of its own (``"PSNR (dB)\npeak: 8-bit (255)"``), for a short axis."""
    kinds = {str(r["peak_kind"]) for r in results if r.get("peak_kind")}
    if not kinds:
        return "PSNR (dB)"
    peak = ("peaks differ: " + ", ".join(sorted(kinds)) if len(kinds) > 1
            else f"peak: {kinds.pop()}")
    return f"PSNR (dB)\n{peak}" if lines == 2 else f"PSNR (dB; {peak})"


#: Colours of individual results (no method's own colour among them), in arrival order.
RESULT_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02",
                  "#a6761d", "#666666", "#17becf", "#bcbd22")
#: Points between two tick labels of a log axis.
TICK_GAP_PT = 6.0
#: Font sizes (points) of the charts' texts: titles and axis labels, tick labels, legends.
TITLE_PT, LABEL_PT, TICK_PT, LEGEND_PT = 9, 8.5, 8, 7


def result_colour(index: int) -> str:
    """The colour of the ``index``-th result of a session (cycling through the palette)."""
    return RESULT_COLOURS[index % len(RESULT_COLOURS)]


def result_name(rec: Record) -> str:
    """A legend name naming the result fully: label, tolerance or ranks, and its mode order
    (``rec["layout"]`` when given: the app's records name how order-invariant methods
    arrange the modes instead, see ``Result.layout``; ``"any"``: nothing)."""
    label = str(rec.get("label") or method_style(str(rec.get("method", "")))["name"])
    if rec.get("eps") is not None:
        what = f"eps {float(rec['eps']):.3g}"
    elif rec.get("ranks"):
        what = "ranks " + "x".join(str(int(r)) for r in rec["ranks"])
    else:
        what = ""
    layout = str(rec.get("layout") or rec.get("order") or "")
    order = f" {layout}" if layout and layout != "any" else ""
    return f"{label} {what}{order}".strip()


def unique_names(records: Sequence[Record]) -> list[str]:
    """:func:`result_name` of each record, made unique (``#id`` added where two agree)."""
    names = [result_name(r) for r in records]
    seen = {n: names.count(n) for n in names}
    return [f"{n} #{r.get('id', k + 1)}" if seen[n] > 1 else n
            for k, (n, r) in enumerate(zip(names, records, strict=True))]


def _colour(rec: Record) -> str:
    return str(rec.get("colour") or method_style(str(rec.get("method", "")))["color"])


def _plottable(records: Sequence[Record], x: str) -> list[Record]:
    return [r for r in records if _finite(r.get(x)) and _finite(r.get("psnr"))
            and float(r[x]) > 0]


def speed_accuracy(ax: Any, results: Sequence[Record],
                   x: Literal["nbytes", "t_random_ms", "t_decompose_s"] = "nbytes",
                   highlight: Sequence[int] = (), marks: Sequence[Record] = (),
                   per_result: bool = False, label_lines: int = 1) -> None:
    """PSNR against size, T_R or T_D, one series per method (joined in order of size).

    Parameters
    ----------
    ax
        A matplotlib Axes.
    results
        Result records (see the module docstring).
    x
        The record key on the x axis (see :data:`SPEED_AXES`).
    highlight
        Record ``id`` values drawn larger (the selected rows).
    marks
        Records drawn apart from the series, ringed and not joined (the Table-1 rows
        beside a sweep: measured separately, so a line through them would mislead).
    per_result
        Colour each point as its result (``record["colour"]``) and name every result in
        the legend (the app); otherwise the legend names the methods (sweeps).
    label_lines
        The PSNR label on one line, or two (see :func:`psnr_label`: a short chart).
    """
    if x not in SPEED_AXES:
        raise ValueError(f"x must be one of {', '.join(SPEED_AXES)}, got {x!r}")
    label, log = SPEED_AXES[x]
    ax.clear()
    methods = sorted({str(r.get("method")) for r in [*results, *marks]})
    drawn = False
    for m in methods:
        st = method_style(m)
        own = [r for r in _plottable(marks, x) if str(r.get("method")) == m]
        if own:
            ax.plot([float(r[x]) for r in own], [float(r["psnr"]) for r in own],
                    linestyle="none", marker=st["marker"], markersize=10,
                    markerfacecolor=st["color"], markeredgecolor="black",
                    markeredgewidth=1.6, zorder=3)
            drawn = True
        rows = [r for r in _plottable(results, x) if str(r.get("method")) == m]
        if not rows:
            continue
        # Points are joined in order of size (the sweep's own parameter), so a measured
        # time that is out of step with its neighbours shows as a kink, not a zigzag.
        rows.sort(key=lambda r: (float(r["nbytes"]) if _finite(r.get("nbytes"))
                                 else float(r[x])))
        xs = [float(r[x]) for r in rows]
        ys = [float(r["psnr"]) for r in rows]
        line = to_rgba(st["color"], 0.9 if x == "nbytes" else 0.35)
        ax.plot(xs, ys, linestyle="-", color=line, marker=None if per_result else st["marker"],
                markersize=5, markerfacecolor=st["color"], markeredgecolor=st["color"],
                label=f"_{st['name']}" if per_result else st["name"])
        hi = [(a, b) for a, b, r in zip(xs, ys, rows, strict=True) if r.get("id") in highlight]
        if hi:
            ax.plot(*zip(*hi, strict=True), linestyle="none", marker=st["marker"],
                    markersize=13, markerfacecolor="none", markeredgecolor="black",
                    label="_selected")
        drawn = True
    if per_result:
        plotted = _plottable(results, x)
        for r, name in zip(plotted, unique_names(plotted), strict=True):
            st = method_style(str(r.get("method")))
            ax.plot([float(r[x])], [float(r["psnr"])], linestyle="none", marker=st["marker"],
                    markersize=7, markerfacecolor=_colour(r), markeredgecolor="black",
                    markeredgewidth=0.6, label=name, zorder=4)
    if log:
        ax.set_xscale("log")
        xs_all = [float(r[x]) for r in _plottable([*results, *marks], x)]
        _log_ticks(ax, xs_all, _bytes_label if x == "nbytes" else lambda v, _pos: f"{v:.3g}")
    ax.set_xlabel(label, fontsize=LABEL_PT)
    ax.set_ylabel(psnr_label([*results, *marks], lines=label_lines), fontsize=LABEL_PT)
    ax.set_title(f"PSNR against {label.split(':')[0].split(' (')[0]}", fontsize=TITLE_PT)
    ax.tick_params(labelsize=TICK_PT)
    ax.grid(True, which="both", alpha=0.3)
    ax.margins(y=0.2)
    _legend_or_empty(ax, drawn)


class _RoomyLogLocator(LogLocator):
    """Major ticks of a log x axis that leave each label room: 1-2-5 per decade where
    they fit, else 1-3, else every decade, else every other decade. It measures the axes
    and the labels (the axis's formatter at :data:`TICK_PT`, the charts' tick size, plus a gap of
    :data:`TICK_GAP_PT`) when the ticks are asked for - at draw time, after the figure's
    layout has sized the axes - so a chart drawn small, or resized, never crowds them."""

    CHOICES = ((10.0, (1.0, 2.0, 5.0)), (10.0, (1.0, 3.0)), (10.0, (1.0,)), (100.0, (1.0,)))

    def __init__(self) -> None:
        super().__init__(base=10, subs=(1.0, 2.0, 5.0))

    def tick_values(self, vmin: float, vmax: float) -> Any:
        axis: Any = self.axis  # an Axis once set_major_locator has run
        ax = getattr(axis, "axes", None)
        if ax is None or vmin <= 0 or vmax <= 0:
            return super().tick_values(vmin, vmax)
        lo, hi = sorted((vmin, vmax))
        width = ax.get_window_extent().width * 72.0 / ax.figure.dpi  # points, as laid out
        fmt = axis.get_major_formatter()
        ticks: Any = None
        span = np.log10(hi / lo) if hi > lo else 1.0
        for base, subs in self.CHOICES:
            self.set_params(base=base, subs=subs)
            ticks = super().tick_values(vmin, vmax)
            shown = [t for t in ticks if lo <= t <= hi]
            at = [width * np.log10(t / lo) / span for t in shown]  # points from the left
            half = [TextPath((0, 0), str(fmt(t, 0)), size=TICK_PT).get_extents().width / 2
                    for t in shown]
            if all(at[k + 1] - at[k] >= half[k] + half[k + 1] + TICK_GAP_PT
                   for k in range(len(shown) - 1)):
                break
        return ticks


def _log_ticks(ax: Any, values: Sequence[float], label: Any) -> None:
    """Limits (at least a decade) and :class:`_RoomyLogLocator` ticks of a log x axis."""
    if not values:
        return
    lo, hi = min(values), max(values)
    if hi / lo < 10:  # show at least a decade so the points are not at the edges
        mid = np.sqrt(lo * hi)
        lo, hi = mid / np.sqrt(10), mid * np.sqrt(10)
        ax.set_xlim(lo, hi)
    else:
        lo, hi = lo / 1.3, hi * 1.3
        ax.set_xlim(lo, hi)
    ax.xaxis.set_major_locator(_RoomyLogLocator())
    ax.xaxis.set_major_formatter(FuncFormatter(label))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _bonds(ranks: Sequence[Any], n: int) -> list[int] | None:
    """The ``n - 1`` inner bond ranks of a train's rank list (with or without the 1s at
    both ends), or None when ``ranks`` is not one."""
    r = [int(v) for v in ranks]
    if len(r) == n + 1 and r[0] == r[-1] == 1:
        return r[1:-1]
    return r if len(r) == n - 1 else None


def rank_profile(ax: Any, results: Sequence[Record], axis_names: Sequence[str] = "xycvl"
                 ) -> None:
    """Ranks of each result, by what they count: one per mode, or one per bond between modes.

    A result with one rank per mode (``len(axis_names)`` ranks) is drawn as bars over the
    modes x, y, c, v, l; one with bond ranks (one fewer, or one more with 1 at both ends) as
    a line over the bonds of its own mode order - each bond's tick names the two modes it
    joins, one line of tick text per order in the chart (in the legend's order), on a row
    of its own under the modes' when there are bars too; any other
    rank list as a dashed level at its largest rank. Every result has its own colour
    (``record["colour"]``, else its method's) and a unique legend entry.
    """
    ax.clear()
    n = len(axis_names)
    ranked = [r for r in results if r.get("ranks")]
    names = dict(zip((id(r) for r in ranked), unique_names(ranked), strict=True))
    per_mode = [r for r in ranked if len(r["ranks"]) == n]
    bonds = [r for r in ranked if _bonds(r["ranks"], n) is not None]
    other = [r for r in ranked if r not in per_mode and r not in bonds]
    width = 0.8 / max(1, len(per_mode))
    for k, r in enumerate(per_mode):
        pos = np.arange(n) + (k - (len(per_mode) - 1) / 2) * width
        ax.bar(pos, [int(v) for v in r["ranks"]], width=width * 0.9, color=_colour(r),
               edgecolor=method_style(str(r.get("method")))["color"], linewidth=1.2,
               label=f"{names[id(r)]} (per mode)")
    orders: list[str] = []
    for r in bonds:
        order = str(r.get("order") or "".join(axis_names))
        if order not in orders:
            orders.append(order)
        inner = _bonds(r["ranks"], n) or []
        ax.plot(np.arange(len(inner)) + 0.5, inner, marker=method_style(
            str(r.get("method")))["marker"], color=_colour(r), linewidth=1.8,
            label=f"{names[id(r)]} (bonds)")
    for r in other:
        ax.axhline(max(int(v) for v in r["ranks"]), color=_colour(r), linestyle="--",
                   label=f"{names[id(r)]} (rank {max(r['ranks'])})")
    bond_labels = ["\n".join(f"{o[k]}\u2013{o[k + 1]}" for o in orders) for k in range(n - 1)]
    if per_mode or not bonds:  # the modes on the axis, the bonds (if any) on a row below
        ax.set_xticks(np.arange(n, dtype=float), list(axis_names), fontsize=TICK_PT)
        if bonds:
            ax.set_xticks(np.arange(n - 1) + 0.5, bond_labels, minor=True, fontsize=TICK_PT)
            ax.tick_params(axis="x", which="minor", pad=4 + 1.6 * TICK_PT, length=0)
    else:
        ax.set_xticks(np.arange(n - 1) + 0.5, bond_labels, fontsize=TICK_PT)
    ax.set_xlim(-0.6, n - 0.4)
    ax.set_xlabel("modes (bars), bonds (lines)"
                  if per_mode and bonds else "bond between modes" if bonds else "mode",
                  fontsize=LABEL_PT)
    ax.set_ylabel("rank", fontsize=LABEL_PT)
    ax.set_yscale("log")
    ax.tick_params(axis="y", labelsize=TICK_PT)
    top = max([int(v) for r in ranked for v in r["ranks"]] or [1])
    ax.set_ylim(0.5, top * 2)  # rank-1 bars stay visible
    ax.set_title("Rank profile" + (f" (bond orders, top to bottom: {', '.join(orders)})"
                                   if len(orders) > 1 else ""), fontsize=TITLE_PT)
    ax.grid(True, axis="y", alpha=0.3)
    _legend_or_empty(ax, bool(ranked))


def sweep_figure(sweep: Sequence[Record], table: Sequence[Record] = (), title: str = "") -> Any:
    """A Figure of three :func:`speed_accuracy` panels: PSNR against size, T_R and T_D.

    Used by ``ttbtf bench table1`` for every material.

    Parameters
    ----------
    sweep
        Sweep points (``ttcore.bench.table1.sweep`` rows, one series per method).
    table
        The Table-1 rows: drawn with their method's marker,
        ringed, and not joined to the sweep's lines.
    title
        Figure title.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4), layout="constrained")
    axes = fig.subplots(1, 3)
    xs: tuple[Literal["nbytes", "t_random_ms", "t_decompose_s"], ...] = (
        "nbytes", "t_random_ms", "t_decompose_s")
    for ax, x in zip(axes, xs, strict=True):
        speed_accuracy(ax, sweep, x=x, marks=table)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:  # the methods are the same in every panel: one legend beside them
        fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False)
    if title:
        rows = ", ".join(str(r["algorithm"]) for r in table if r.get("algorithm"))
        fig.suptitle(f"{title} (outlined: the Table-1 rows{' ' + rows if rows else ''})",
                     fontsize=10)
    return fig


def write_sweep_charts(stem: str | Path, sweep: Sequence[Record],
                       table: Sequence[Record] = (), title: str = "") -> list[Path]:
    """Write :func:`sweep_figure` as ``stem.png`` and ``stem.svg``; returns the two paths."""

    stem = Path(stem)
    fig = sweep_figure(sweep, table, title)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    # 300 dpi PNG; the same numbers give the same SVG, so rerunning leaves no diff
    for p in paths:
        save_figure(fig, p, metadata={"Title": title} if title else None)
    return paths


def _legend_or_empty(ax: Any, drawn: bool) -> None:
    """The legend beside the axes (outside the data), or a note that there is nothing."""
    if drawn and ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=LEGEND_PT, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  borderaxespad=0.0, frameon=False)
    elif not drawn:
        ax.text(0.5, 0.5, "no results yet", ha="center", va="center", transform=ax.transAxes,
                color="gray")


def save_figure(fig: Any, path: str | Path, size: tuple[float, float] | None = None,
                dpi: int = 300, metadata: Mapping[str, str] | None = None) -> None:
    """Save ``fig`` as PNG (at ``dpi``) or SVG by the suffix, at ``size`` inches if given.

    ``metadata`` (e.g. ``Title``, ``Description``) goes into the file; SVGs are
    reproducible (fixed ids, no date).
    """
    import matplotlib

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".png", ".svg"):
        raise ValueError(f"{path}: charts are saved as .png or .svg")
    meta = {"Software" if suffix == ".png" else "Creator": "ttbtf", **(metadata or {})}
    old = fig.get_size_inches().copy()
    try:
        if size is not None:
            fig.set_size_inches(*size)
        if suffix == ".svg":
            with matplotlib.rc_context({"svg.hashsalt": "ttbtf"}):
                fig.savefig(path, metadata={**meta, "Date": None})
        else:
            fig.savefig(path, dpi=dpi, metadata=meta)
    finally:
        fig.set_size_inches(*old)
