"""The Error maps tab: each shown method's error per texel at the chosen directions, and
over all (view, light) pairs at a texel (or averaged over a sample of texels).

One row per method (its label and settings in the titles), on one colour scale per
column for all methods by default - so they compare by eye - or one per map, with a
colour bar beside every map. While newer maps are computed the old ones stay, marked
"updating"; the angular maps' progress shows in a bar with a Cancel button.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from qtpy.QtCore import Signal
from qtpy.QtWidgets import QCheckBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from .widgets import button, progress_bar, scroll_area, set_progress

__all__ = ["ErrorMapsWidget", "MapRow"]

#: A row of maps is at least this many pixels high, or this many text lines.
ROW_MIN, ROW_FONTS = 200, 13


@dataclass
class MapRow:
    """One method's maps: its name, title text, and the spatial / angular errors."""

    method: str
    title: str
    colour: str = "#000000"
    spatial: np.ndarray | None = None
    angular: np.ndarray | None = None


def shared_tops(rows: list[MapRow], shared: bool) -> tuple[dict[str, float], dict[str, float]]:
    """The colour scale tops (spatial, angular) per method: one for all when ``shared``."""
    def top(a: np.ndarray | None) -> float:
        return float(np.max(a)) if a is not None and a.size and np.max(a) > 0 else 1.0

    sp = {r.method: top(r.spatial) for r in rows}
    an = {r.method: top(r.angular) for r in rows}
    if shared:
        sp = dict.fromkeys(sp, max(sp.values(), default=1.0))
        an = dict.fromkeys(an, max(an.values(), default=1.0))
    return sp, an


class ErrorMapsWidget(QWidget):
    """Error per texel and over the directions, one row per method.

    Click a texel in a spatial map to get its angular maps; tick "average" for the
    RMS over a random sample of texels instead.

    Signals
    -------
    texel_clicked(int, int)
        (x, y) of the clicked texel.
    average_toggled(bool)
        The "average over texels" box changed.
    cancel_requested()
        The user cancelled the angular maps being computed.
    """

    texel_clicked = Signal(int, int)
    average_toggled = Signal(bool)
    cancel_requested = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        top = QHBoxLayout()
        self.info = QLabel("Select or compute a result to see its errors")
        self.info.setWordWrap(True)
        self.average = QCheckBox("Angular maps: average over texels")
        self.average.setToolTip("Show the RMS over a random sample of texels instead of the "
                                "clicked texel")
        self.average.toggled.connect(self.average_toggled)
        top.addWidget(self.info, 1)
        top.addWidget(self.average)
        lay.addLayout(top)
        busy = QHBoxLayout()
        self.busy_label = QLabel()
        self.busy_bar = progress_bar("Progress of the angular error maps being computed")
        self.busy_cancel = button("Cancel", "Stop computing the angular maps (the old ones "
                                  "stay, marked as such)", self.cancel_requested)
        busy.addWidget(self.busy_label)
        busy.addWidget(self.busy_bar, 1)
        busy.addWidget(self.busy_cancel)
        lay.addLayout(busy)
        self.figure = Figure(figsize=(8, 3), layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.canvas.setToolTip("Left: error per texel at the chosen view and light (click a "
                               "texel). Right: error over all views x lights.")
        # each method's row keeps a readable height; more rows than fit scroll
        self.area = scroll_area(self.canvas, frame=False)
        lay.addWidget(self.area, 1)
        self.texel: tuple[int, int] = (0, 0)
        self.encoding = "srgb8"
        self.shared = True
        self.rows: list[MapRow] = []
        self.spatial_note = "needs a result and the original"
        self.spatial_hint = ""
        self.angular_note = ""
        self.stale: set[str] = set()  # "spatial" and/or "angular" while newer maps come
        self._spatial_axes: list[Any] = []
        self.canvas.mpl_connect("button_press_event", self._clicked)
        self.set_busy(None)
        self.redraw()

    def unit(self, short: bool = False) -> str:
        """What the colour scale measures, for the open dataset's encoding (``short``: for
        a colour bar in a viewport cell)."""
        if self.encoding == "linear":
            return "RMS error (linear)" if short else "RMS error (linear radiance)"
        return "RMS error (0-255)" if short else "RMS error (8-bit levels, 0-255)"

    # ---- what to show ----------------------------------------------------------------
    def set_rows(self, rows: list[MapRow]) -> None:
        """The methods to show (their maps are kept where the method stays)."""
        old = {r.method: r for r in self.rows}
        for r in rows:
            if r.method in old and r.spatial is None:
                r.spatial = old[r.method].spatial
            if r.method in old and r.angular is None:
                r.angular = old[r.method].angular
        self.rows = rows
        self.redraw()

    def set_spatial(self, maps: Mapping[str, np.ndarray], note: str) -> None:
        """Per-method error per texel (methods without one show none); ``note`` says which
        directions they are for."""
        for r in self.rows:
            r.spatial = maps.get(r.method)
        self.spatial_note = note
        self.stale.discard("spatial")
        self.redraw()

    def set_spatial_hint(self, hint: str) -> None:
        """Words after the per-texel maps' note (scene mode: how to choose their slice)."""
        self.spatial_hint = hint
        self.redraw()

    def set_angular(self, maps: Mapping[str, np.ndarray], note: str) -> None:
        for r in self.rows:
            r.angular = maps.get(r.method)
        self.angular_note = note
        self.stale.discard("angular")
        self.redraw()

    def mark_stale(self, what: str, stale: bool = True) -> None:
        """Newer ``"spatial"`` or ``"angular"`` maps are on their way (``stale=False``: none
        are any more, the shown ones stand for what their notes say)."""
        if stale == (what in self.stale):
            return
        if stale:
            self.stale.add(what)
        else:
            self.stale.discard(what)
        self.redraw()

    def set_busy(self, fraction: float | None, message: str = "") -> None:
        """Progress of the angular maps (None: nothing running)."""
        on = fraction is not None
        for w in (self.busy_label, self.busy_bar, self.busy_cancel):
            w.setVisible(on)
        if fraction is not None:
            self.busy_label.setText(f"Angular maps: {message}")
            set_progress(self.busy_bar, fraction)

    def set_shared(self, shared: bool) -> None:
        self.shared = bool(shared)
        self.redraw()

    # ---- drawing -----------------------------------------------------------------------
    def _clicked(self, event: Any) -> None:
        if event.inaxes in self._spatial_axes and event.xdata is not None:
            x, y = int(round(event.xdata)), int(round(event.ydata))
            self.texel = (x, y)
            self.texel_clicked.emit(x, y)

    def row_height(self) -> int:
        """The pixels one method's row of maps gets (titles, labels and ticks included)."""
        return max(ROW_MIN, int(ROW_FONTS * self.fontMetrics().height()))

    def redraw(self) -> None:
        scale = "one scale for all methods" if self.shared else "one scale per map"
        self.info.setText(f"Colour: {self.unit()}, 0 black to the top of the scale yellow "
                          f"({scale}; the toggle is above the 3-D view). Left: per texel, "
                          f"{self.spatial_note}{self.spatial_hint}. Right: over views x lights, "
                          f"{self.angular_note or 'click a texel'}.")
        self.figure.clear()
        self._spatial_axes = []
        rows = self.rows
        self.canvas.setMinimumHeight(self.row_height() * max(1, len(rows)))
        if not rows:
            ax = self.figure.subplots()
            ax.set_axis_off()
            ax.text(0.5, 0.5, "no result to show", ha="center", va="center",
                    transform=ax.transAxes, color="gray")
            self.canvas.draw_idle()
            return
        sp_top, an_top = shared_tops(rows, self.shared)
        axes = np.atleast_2d(self.figure.subplots(len(rows), 2, squeeze=False))
        for r, (ax_s, ax_a) in zip(rows, axes, strict=True):
            self._spatial_axes.append(ax_s)
            self._draw(ax_s, r.spatial, sp_top[r.method], r, f"{r.title}: per texel",
                       "x (texel column)", "y (texel row)", "spatial")
            self._draw(ax_a, r.angular, an_top[r.method], r, "over views x lights",
                       "light index", "view index", "angular")
            if r.spatial is not None:
                ax_s.plot([self.texel[0]], [self.texel[1]], marker="+", color="cyan",
                          markersize=10)
        self.canvas.draw_idle()

    def _draw(self, ax: Any, data: np.ndarray | None, vmax: float, row: MapRow, what: str,
              xl: str, yl: str, kind: str) -> None:
        ax.set_xlabel(xl, fontsize=8)
        ax.set_ylabel(yl, fontsize=8)
        ax.tick_params(labelsize=7)
        stale = " (updating...)" if kind in self.stale else ""
        ax.set_title(f"{what}{stale}", fontsize=8, color=row.colour, wrap=True)
        if data is None:
            ax.text(0.5, 0.5, "nothing to show", ha="center", va="center",
                    transform=ax.transAxes, color="gray")
            return
        im = ax.imshow(data, cmap="inferno", vmin=0.0, vmax=vmax, interpolation="nearest",
                       alpha=0.45 if stale else 1.0)
        cb = self.figure.colorbar(im, ax=ax, shrink=0.9)
        cb.set_label(f"max {float(np.max(data)):.3g}", fontsize=7)  # the unit: in the info line
        cb.ax.tick_params(labelsize=7)

    def save(self, path: str, metadata: dict[str, str] | None = None) -> None:
        from ..charts import save_figure

        save_figure(self.figure, path, metadata=metadata)
