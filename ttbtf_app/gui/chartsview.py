"""The Charts tab: rank profile and PSNR against size / T_R / T_D of every result.

Each result has its own colour (the same as its swatch in the Results table) and one
legend entry naming its method and settings; legends sit beside the data. File >
Export chart writes a 300 dpi PNG or an SVG at the size chosen here.
"""

from __future__ import annotations

from typing import Any

from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from qtpy.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFrame,
    QHBoxLayout,
    QLabel,
    QScrollArea,
    QVBoxLayout,
    QWidget,
)

from .. import charts

__all__ = ["ChartsWidget"]

CM = 1 / 2.54
#: The charts' smallest size in pixels (width, height): both charts and the legend of a
#: few results fit (the Charts tab at the window's minimum size is a little larger).
MIN_CANVAS = (480, 165)
#: A legend line's height in ems of :data:`ttbtf_app.charts.LEGEND_PT` (the text, and
#: matplotlib's ``labelspacing`` of 0.5 em), and the canvas's height beside the legend
#: (the title above it, padding) in pixels.
LEGEND_LINE_EM, LEGEND_REST_PX = 1.75, 48


class ChartsWidget(QWidget):
    """Rank profile and PSNR against size / T_R / T_D for every result of the session."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.setSpacing(2)
        top = QHBoxLayout()
        self.x_axis = QComboBox()
        for key, (label, _) in charts.SPEED_AXES.items():
            self.x_axis.addItem(label, key)
        self.x_axis.setToolTip("What the speed/accuracy chart puts on the x axis")
        self.export_w = QDoubleSpinBox()
        self.export_h = QDoubleSpinBox()
        for spin, value, what in ((self.export_w, 24.0, "width"), (self.export_h, 9.0,
                                                                   "height")):
            spin.setRange(4.0, 60.0)
            spin.setDecimals(1)
            spin.setSuffix(" cm")
            spin.setValue(value)
            spin.setToolTip(f"The {what} of an exported chart (File > Export chart: PNG at "
                            "300 dpi, or SVG)")
        top.addWidget(QLabel("PSNR against:"))
        top.addWidget(self.x_axis)
        top.addStretch(1)
        top.addWidget(QLabel("Export size:"))
        top.addWidget(self.export_w)
        top.addWidget(QLabel("x"))
        top.addWidget(self.export_h)
        lay.addLayout(top)
        self.figure = Figure(figsize=(9, 3), layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        # below this the two charts and their legend do not fit: the tab scrolls instead
        self.canvas.setMinimumSize(*MIN_CANVAS)
        self.canvas.setToolTip("Charts of every result in the session (File > Export chart)")
        self.area = QScrollArea()
        self.area.setWidgetResizable(True)
        self.area.setFrameShape(QFrame.Shape.NoFrame)
        self.area.setWidget(self.canvas)
        lay.addWidget(self.area, 1)
        self.ax_ranks, self.ax_speed = self.figure.subplots(1, 2)
        self._records: list[dict[str, Any]] = []
        self._highlight: list[int] = []
        self.x_axis.currentIndexChanged.connect(lambda _i: self.redraw())
        self.redraw()

    @property
    def records(self) -> list[dict[str, Any]]:
        return list(self._records)

    def set_records(self, records: list[dict[str, Any]], highlight: list[int] | None = None
                    ) -> None:
        self._records = records
        self._highlight = highlight or []
        self.redraw()

    def redraw(self) -> None:
        charts.rank_profile(self.ax_ranks, self._records)
        charts.speed_accuracy(self.ax_speed, self._records, x=self.x_axis.currentData(),
                              highlight=self._highlight, per_result=True, label_lines=2)
        # the legend's lines set how tall the charts must be; beyond that the tab scrolls
        entries = len(self.ax_speed.get_legend_handles_labels()[1])
        line = LEGEND_LINE_EM * charts.LEGEND_PT * self.figure.dpi / 72.0
        self.canvas.setMinimumHeight(max(MIN_CANVAS[1],
                                         int(LEGEND_REST_PX + line * entries + 0.5)))
        # one legend names each result once (the speed chart's): a result has one colour in
        # both charts, and the rank chart's own legend took the width its data needs
        legend = self.ax_ranks.get_legend()
        if legend is not None and self.ax_speed.get_legend() is not None:
            legend.remove()
        self.canvas.draw_idle()

    def export_size(self) -> tuple[float, float]:
        """The export size in inches."""
        return self.export_w.value() * CM, self.export_h.value() * CM

    def save(self, path: str, metadata: dict[str, str] | None = None) -> None:
        """PNG (300 dpi) or SVG by the file name's suffix, at :meth:`export_size`."""
        charts.save_figure(self.figure, path, size=self.export_size(), metadata=metadata)
        self.canvas.draw_idle()
