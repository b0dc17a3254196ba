"""The results table: one row per compressed BTF, sortable, filterable, exportable as CSV."""

from __future__ import annotations

import csv
import os
from typing import Any

from qtpy.QtCore import (
    QAbstractTableModel,
    QModelIndex,
    QPersistentModelIndex,
    QSortFilterProxyModel,
    Qt,
    Signal,
)
from qtpy.QtGui import QColor
from qtpy.QtWidgets import (
    QAbstractItemView,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QTableView,
    QVBoxLayout,
    QWidget,
)

from ..charts import RESULT_COLOURS
from ..session import Result, listed_methods, method_colour

#: What Qt's model methods take as an index.
Index = QModelIndex | QPersistentModelIndex

__all__ = ["COLUMNS", "ResultsModel", "ResultsProxy", "ResultsView", "write_csv"]

# (key, header, tooltip, format)
COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("label", "Method", "The method; (1)/(2): the seed paper's pair matched to a result (same "
     "PSNR, same size)", "{}"),
    ("layout", "Order", "The mode order used; an order-invariant method shows what it "
     "factorises instead (xyc|vl: the (x,y,c) x (v,l) unfolding; any: any order)", "{}"),
    ("setting", "Setting", "Requested relative error (eps), or fixed ranks", "{}"),
    ("ranks", "Ranks", "The ranks the result has (bond ranks or ranks per mode, by method)",
     "{}"),
    ("nbytes", "KB", "Size of the stored coefficients in KB (16-bit unless chosen otherwise)",
     "{:,.1f}"),
    ("compression_ratio", "Ratio", "Raw 8-bit size / compressed size", "{:.1f}"),
    ("psnr", "PSNR (dB)", "20 log10(peak / RMSE) over all values", "{:.2f}"),
    ("peak_kind", "Peak", "The PSNR's peak: 255 for 8-bit data; for HDR (linear) data the "
     "data maximum", "{}"),
    ("relative_error", "Rel. err.", "Relative error ||A - A~|| / ||A||", "{:.4f}"),
    ("t_decompose_s", "T_D (s)", "Time to compress", "{:.2f}"),
    ("t_random_ms", "T_R (ms)", "Mean time to decode one texel (3 colours) at random", "{:.4f}"),
    ("ops_per_texel", "Ops", "Floating-point operations per decoded texel", "{:.0f}"),
)
SORT_ROLE = Qt.ItemDataRole.UserRole + 1
#: Columns given up first when the table is narrower than all of them (the CSV keeps all).
DROP_ORDER = ("ops_per_texel", "peak_kind", "compression_ratio", "t_decompose_s", "relative_error",
              "layout")


def _cell(rec: dict[str, Any], key: str) -> Any:
    if key == "setting":
        return "eps {:g}".format(rec["eps"]) if rec.get("eps") is not None else "fixed ranks"
    if key == "ranks":
        return "x".join(str(r) for r in rec.get("ranks") or ())
    if key == "nbytes":
        return None if rec.get("nbytes") is None else rec["nbytes"] / 1024
    return rec.get(key)


class ResultsModel(QAbstractTableModel):
    """Holds :class:`~ttbtf_app.session.Result` objects in the order they arrived."""

    def __init__(self, parent: Any = None) -> None:
        super().__init__(parent)
        self._results: list[Result] = []
        self._records: list[dict[str, Any]] = []

    # ---- data ------------------------------------------------------------------------
    def add(self, results: list[Result]) -> None:
        if not results:
            return
        n = len(self._results)
        self.beginInsertRows(QModelIndex(), n, n + len(results) - 1)
        for r in results:
            self._records.append(dict(r.record(), colour=self._next_colour(r)))
            self._results.append(r)
        self.endInsertRows()

    def _next_colour(self, r: Result) -> str:
        """A result's own colour: its method's for the method's first result (so captions,
        swatches and charts agree with the registry's colours), then the first colour of
        :data:`~ttbtf_app.charts.RESULT_COLOURS` no result holds (cycling when all do)."""
        used = [rec["colour"] for rec in self._records]
        own = method_colour(r.method)
        if own not in used and all(x.method != r.method for x in self._results):
            return own
        free = [c for c in RESULT_COLOURS if c not in used]
        return free[0] if free else RESULT_COLOURS[len(used) % len(RESULT_COLOURS)]

    def colour_of(self, result: Result) -> str | None:
        """The colour of ``result``'s swatch and chart series (None: not in the table)."""
        for r, rec in zip(self._results, self._records, strict=True):
            if r.id == result.id:
                return str(rec["colour"])
        return None

    def clear(self) -> None:
        self.beginResetModel()
        self._results, self._records = [], []
        self.endResetModel()

    def result(self, row: int) -> Result:
        return self._results[row]

    def results(self) -> list[Result]:
        return list(self._results)

    def records(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self._records]

    # ---- Qt model --------------------------------------------------------------------
    def rowCount(self, parent: Index = QModelIndex()) -> int:  # noqa: B008, N802
        return 0 if parent.isValid() else len(self._results)

    def columnCount(self, parent: Index = QModelIndex()) -> int:  # noqa: B008, N802
        return 0 if parent.isValid() else len(COLUMNS)

    def data(self, index: Index, role: int = Qt.ItemDataRole.DisplayRole) -> Any:
        if not index.isValid():
            return None
        rec = self._records[index.row()]
        key, _, tip, fmt = COLUMNS[index.column()]
        value = _cell(rec, key)
        if role == Qt.ItemDataRole.DisplayRole:
            if value is None:
                return "-"
            return fmt.format(value) if isinstance(value, (int, float)) else str(value)
        if role == SORT_ROLE:
            return value if value is not None else float("-inf")
        if role == Qt.ItemDataRole.ToolTipRole:
            where = "" if rec.get("source") == "session" else f"\nfrom {rec.get('source')}"
            return f"{tip}{where}"
        if role == Qt.ItemDataRole.DecorationRole and key == "label":
            return QColor(rec["colour"])  # the result's colour in the charts
        if role == Qt.ItemDataRole.TextAlignmentRole and isinstance(value, (int, float)):
            return int(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        return None

    def headerData(self, section: int, orientation: Qt.Orientation,  # noqa: N802
                   role: int = Qt.ItemDataRole.DisplayRole) -> Any:
        if orientation != Qt.Orientation.Horizontal:
            return None
        if role == Qt.ItemDataRole.DisplayRole:
            return COLUMNS[section][1]
        if role == Qt.ItemDataRole.ToolTipRole:
            return COLUMNS[section][2]
        return None


class ResultsProxy(QSortFilterProxyModel):
    """Sorts numerically (by :data:`SORT_ROLE`) and filters by method text."""

    def __init__(self, parent: Any = None) -> None:
        super().__init__(parent)
        self.setSortRole(SORT_ROLE)
        self.setFilterKeyColumn(0)
        self.setFilterCaseSensitivity(Qt.CaseSensitivity.CaseInsensitive)

    def lessThan(self, left: Index, right: Index) -> bool:  # noqa: N802
        a, b = left.data(SORT_ROLE), right.data(SORT_ROLE)
        try:
            return bool(a < b)
        except TypeError:
            return str(a) < str(b)


class ResultsView(QWidget):
    """The Results tab: a filter, the sortable table of every result, and Export CSV.

    Signals
    -------
    selected(list)
        The results of the rows the user selected (in table order; never empty).
    export_requested()
        The user pressed Export CSV.
    """

    selected = Signal(list)
    export_requested = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        tl = QVBoxLayout(self)
        tl.setContentsMargins(2, 2, 2, 2)
        frow = QHBoxLayout()
        self.filter = QLineEdit()
        shorts = ", ".join(m.short for m in listed_methods())
        self.filter.setPlaceholderText(f"Filter by method (e.g. {shorts})")
        self.filter.setToolTip("Show only rows whose method contains this text")
        self.export_csv_button = QPushButton("Export CSV...")
        self.export_csv_button.setToolTip("Save the table as CSV")
        frow.addWidget(self.filter, 1)
        frow.addWidget(self.export_csv_button)
        tl.addLayout(frow)
        self.model = ResultsModel(self)
        self.proxy = ResultsProxy(self)
        self.proxy.setSourceModel(self.model)
        self.table = QTableView()
        self.table.setModel(self.proxy)
        self.table.setSortingEnabled(True)
        self.table.sortByColumn(-1, Qt.SortOrder.AscendingOrder)  # arrival order until asked
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.ExtendedSelection)
        header = self.table.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)
        self.table.setToolTip("One row per result; select rows to show them in the views")
        self.table.resizeColumnsToContents()
        tl.addWidget(self.table, 1)
        self.filter.textChanged.connect(self.proxy.setFilterFixedString)
        self.export_csv_button.clicked.connect(self.export_requested)
        self.table.selectionModel().selectionChanged.connect(lambda *_: self._selection())
        self.hidden_note = QLabel()
        self.hidden_note.setToolTip("Columns that do not fit at this width (all are in the "
                                    "CSV export)")
        frow.insertWidget(1, self.hidden_note)

    def add(self, results: list[Result]) -> None:
        self.model.add(results)
        self.fit()

    def clear(self) -> None:
        self.model.clear()

    def fit(self) -> None:
        """Show as many columns as fit without scrolling sideways, dropping the least
        needed first (:data:`DROP_ORDER`); the note beside the filter names the others."""
        keys = [c[0] for c in COLUMNS]
        for k in range(len(keys)):
            self.table.setColumnHidden(k, False)
        self.table.resizeColumnsToContents()
        header = self.table.horizontalHeader()
        room = self.table.viewport().width()
        widths = {k: max(header.sectionSizeHint(i), self.table.sizeHintForColumn(i))
                  for i, k in enumerate(keys)}
        hidden: list[str] = []
        for key in DROP_ORDER:
            if sum(w for k, w in widths.items() if k not in hidden) <= room:
                break
            hidden.append(key)
            self.table.setColumnHidden(keys.index(key), True)
        names = [COLUMNS[keys.index(k)][1] for k in hidden]
        self.hidden_note.setText(f"(hidden: {', '.join(names)})" if names else "")

    def resizeEvent(self, event: Any) -> None:  # noqa: N802
        super().resizeEvent(event)
        self.fit()

    def _selection(self) -> None:
        rows = sorted({self.proxy.mapToSource(i).row()
                       for i in self.table.selectionModel().selectedRows()})
        if rows:
            self.selected.emit([self.model.result(r) for r in rows])


CSV_FIELDS = ("label", "method", "order", "layout", "eps", "ranks", "nbytes", "compression_ratio",
              "psnr", "peak_kind", "relative_error", "t_decompose_s", "t_random_ms",
              "ops_per_texel", "source")


def write_csv(path: str | os.PathLike[str], records: list[dict[str, Any]]) -> None:
    """Write result records as CSV (ranks joined with 'x'), atomically."""
    from ttcore import atomic_open

    with atomic_open(path, "w") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for rec in records:
            row = dict(rec)
            row["ranks"] = "x".join(str(r) for r in rec.get("ranks") or ())
            w.writerow(row)
