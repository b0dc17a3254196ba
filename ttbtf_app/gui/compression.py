"""The Compression panel: which methods to run and with which parameters, read from the
registry (:mod:`ttcore.methods`) - one check box per method, the shared tolerance, a ranks
box per method that takes ranks, the mode order for the methods it applies to, storage,
Run. A control a chosen method does not take is disabled; the panel names no method."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from qtpy.QtCore import QSize, Qt, Signal
from qtpy.QtWidgets import (
    QAbstractItemView,
    QButtonGroup,
    QCheckBox,
    QDoubleSpinBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QPushButton,
    QRadioButton,
    QSlider,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

import ttcore
from ttcore.btf import AXES
from ttcore.codec import Storage

from .. import session as ses
from ..session import JobSpec

__all__ = ["CompressionPanel"]

EPS_MIN, EPS_MAX, SLIDER_STEPS = 1e-3, 0.5, 200
#: Starting values of fixed ranks: one per axis, or one cap for every bond.
AXIS_RANKS, ONE_RANK = (16, 16, 3, 16, 16), 32


class RankBox(QGroupBox):
    """How one method's ranks are chosen: from the tolerance, or fixed (as its Param says)."""

    def __init__(self, method: Any, parent: QWidget | None = None) -> None:
        super().__init__(f"{method.label} ranks", parent)
        self.method = method
        param = method.ranks
        self.setToolTip(f"How the {method.label} ranks are chosen ({param.help})")
        bl = QVBoxLayout(self)
        self.from_eps = QRadioButton("From the tolerance")
        self.from_eps.setToolTip(f"{method.label} chooses its ranks for the tolerance")
        self.fixed = QRadioButton("Fixed:")
        self.fixed.setToolTip(f"Use the ranks typed here ({param.help}); the tolerance then "
                              f"does not apply to {method.label}")
        group = QButtonGroup(self)
        group.addButton(self.from_eps)
        group.addButton(self.fixed)
        self.from_eps.setChecked(True)
        row = QHBoxLayout()
        row.addWidget(self.from_eps)
        row.addWidget(self.fixed)
        row.addStretch(1)
        bl.addLayout(row)
        grid = QGridLayout()
        per_axis = len(AXES) in param.counts
        names = AXES if per_axis else (param.help or param.name,)
        defaults = AXIS_RANKS if per_axis else (ONE_RANK,)
        self.spins: list[QSpinBox] = []
        for k, (name, default) in enumerate(zip(names, defaults, strict=True)):
            s = QSpinBox()
            s.setRange(1, 4096)
            s.setValue(default)
            s.setToolTip(f"{method.label} rank" + (f" of mode {name}" if per_axis else
                                                  f": {name}"))
            if per_axis:
                grid.addWidget(QLabel(name), 0, k, alignment=Qt.AlignmentFlag.AlignCenter)
            grid.addWidget(s, 1, k)
            self.spins.append(s)
        bl.addLayout(grid)
        self.match: QCheckBox | None = None
        if ses.matchable(method.name):
            others = ", ".join(m.short for m in ses.matchers(method.name))
            self.match = QCheckBox(f"Also match {others}: (1) same PSNR, (2) same size")
            self.match.setToolTip(f"After the {method.label} job, the seed paper's pairs: the "
                                  f"smallest {others} result with at least its PSNR (1) and the "
                                  "best PSNR within its size (2)")
            bl.addWidget(self.match)
        self.fixed.toggled.connect(self._update)
        self._update()

    def _update(self) -> None:
        for s in self.spins:
            s.setEnabled(self.fixed.isChecked())

    def ranks(self) -> int | tuple[int, ...] | None:
        """The fixed ranks as the method takes them, or None (ranks from the tolerance)."""
        if not self.fixed.isChecked():
            return None
        value = self.method.ranks.parse([s.value() for s in self.spins])
        return value if isinstance(value, int) else tuple(value)

    def state(self) -> dict[str, Any]:
        return {"fixed": self.fixed.isChecked(), "values": [s.value() for s in self.spins],
                "match": bool(self.match is not None and self.match.isChecked())}

    def restore(self, st: dict[str, Any]) -> None:
        (self.fixed if st.get("fixed") else self.from_eps).setChecked(True)
        for s, v in zip(self.spins, st.get("values", []), strict=False):
            s.setValue(int(v))
        if self.match is not None:
            self.match.setChecked(bool(st.get("match", False)))


class OrderBox(QGroupBox):
    """The mode order: drag the modes or move the chosen one earlier / later; or automatic."""

    changed = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Mode order", parent)
        self.setToolTip("Order of the modes in the decomposition (for the methods it changes)")
        ol = QVBoxLayout(self)
        self.list = QListWidget()
        self.list.setFlow(QListWidget.Flow.LeftToRight)
        self.list.setDragDropMode(QAbstractItemView.DragDropMode.InternalMove)
        self.list.setDefaultDropAction(Qt.DropAction.MoveAction)
        self.list.setSpacing(2)
        self.list.setFixedHeight(self.fontMetrics().height() * 2 + 16)
        self.list.setToolTip("Drag a mode to reorder, or select it and use Earlier / Later")
        self.list.model().rowsMoved.connect(lambda *_: self.changed.emit())
        ol.addWidget(self.list)
        row = QHBoxLayout()
        self.earlier = QPushButton("\u25c0 Earlier")
        self.earlier.setToolTip("Move the selected mode one place to the left")
        self.later = QPushButton("Later \u25b6")
        self.later.setToolTip("Move the selected mode one place to the right")
        self.default = QPushButton("Paper default")
        self.default.setToolTip("Reset to the paper's order x, y, c, v, l")
        self.auto = QCheckBox("Automatic")
        self.auto.setToolTip("Let ttcore choose the order with the fewest parameters")
        for w in (self.earlier, self.later, self.default, self.auto):
            row.addWidget(w)
        row.addStretch(1)
        ol.addLayout(row)
        self.cost_note = QLabel()
        self.cost_note.setWordWrap(True)
        self.cost_note.setToolTip("What the mode order changes for an order-dependent "
                                  "method")
        ol.addWidget(self.cost_note)
        self.changed.connect(self._explain)
        self.earlier.clicked.connect(lambda: self.move_mode(-1))
        self.later.clicked.connect(lambda: self.move_mode(1))
        self.default.clicked.connect(lambda: self.set_order(AXES))
        self.auto.toggled.connect(self._auto)
        self.set_order(AXES)

    def order(self) -> tuple[str, ...]:
        return tuple(self.list.item(i).text() for i in range(self.list.count()))

    def set_order(self, order: Iterable[Any]) -> None:
        names = [str(o) for o in order]
        if sorted(names) != sorted(AXES):
            names = list(AXES)
        self.list.clear()
        self.list.addItems(names)
        side = self.fontMetrics().height() * 2
        for i in range(self.list.count()):
            self.list.item(i).setSizeHint(QSize(side + 8, side))
            self.list.item(i).setTextAlignment(Qt.AlignmentFlag.AlignCenter)
        self.changed.emit()

    def move_mode(self, step: int) -> None:
        """Move the selected mode ``step`` places (negative: earlier)."""
        row = self.list.currentRow()
        new = row + step
        if row < 0 or not 0 <= new < self.list.count():
            return
        item = self.list.takeItem(row)
        self.list.insertItem(new, item)
        self.list.setCurrentRow(new)
        self.changed.emit()

    def _explain(self) -> None:
        if self.auto.isChecked():
            self.cost_note.setText("Automatic: ttcore picks the order with the fewest "
                                   "parameters; the table shows the one it used.")
            self.cost_note.setStyleSheet("")
            return
        self.cost_note.setText(ses.order_note(self.order()))
        self.cost_note.setStyleSheet("")

    def _auto(self, on: bool) -> None:
        for w in (self.list, self.earlier, self.later, self.default):
            w.setEnabled(not on)
        self.changed.emit()


class CompressionPanel(QWidget):
    """Methods, tolerance (log slider + field), ranks per method, mode order, storage, Run.

    Signals
    -------
    run_requested()
        The user pressed Run.
    methods_changed(list)
        The chosen method names changed.
    """

    run_requested = Signal()
    methods_changed = Signal(list)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 4, 6, 4)
        mbox = QGroupBox("Methods")
        mbox.setToolTip("The methods to run, and to show side by side")
        ml = QHBoxLayout(mbox)
        self.method_checks: dict[str, QCheckBox] = {}
        for m in ses.listed_methods():
            cb = QCheckBox(m.label)
            cb.setToolTip(f"{m.label}: {m.summary}; one job per chosen method")
            cb.toggled.connect(lambda _on: self._methods_toggled())
            ml.addWidget(cb)
            self.method_checks[m.name] = cb
        ml.addStretch(1)
        lay.addWidget(mbox)

        form = QFormLayout()
        lay.addLayout(form)
        tol = QHBoxLayout()
        self.eps_slider = QSlider(Qt.Orientation.Horizontal)
        self.eps_slider.setRange(0, SLIDER_STEPS)
        self.eps_slider.setToolTip("Target relative error ||A - A~|| / ||A|| on a log scale "
                                   f"from {EPS_MIN:g} to {EPS_MAX:g}")
        self.eps_field = QDoubleSpinBox()
        self.eps_field.setDecimals(4)
        self.eps_field.setRange(EPS_MIN, EPS_MAX)
        self.eps_field.setSingleStep(0.005)
        self.eps_field.setToolTip("Target relative error (type a value)")
        tol.addWidget(self.eps_slider, 1)
        tol.addWidget(self.eps_field)
        self.tolerance_label = QLabel("Tolerance:")
        form.addRow(self.tolerance_label, tol)
        self.eps_slider.valueChanged.connect(self._slider_moved)
        self.eps_field.valueChanged.connect(self._field_changed)

        self.rank_boxes: dict[str, RankBox] = {}
        for m in ses.listed_methods():
            if m.ranks is not None:
                box = RankBox(m)
                box.fixed.toggled.connect(lambda _on: self._update())
                lay.addWidget(box)
                self.rank_boxes[m.name] = box
        self.order_box = OrderBox()
        lay.addWidget(self.order_box)

        self.half = QCheckBox("16-bit storage")
        self.half.setChecked(True)
        self.half.setToolTip("Store coefficients as float16 (as the paper counts sizes)")
        lay.addWidget(self.half)
        # the window places Run outside the scrolled settings, so it is always in sight
        self.run = QPushButton("Run")
        self.run.setToolTip("Queue one compression job per chosen method (Ctrl+R)")
        self.run.clicked.connect(self.run_requested)
        lay.addStretch(1)
        self.set_eps(ttcore.methods.DEFAULT_EPS)
        self.set_methods(self.method_checks)

    # ---- the chosen methods ----------------------------------------------------------
    def methods(self) -> list[str]:
        """Names of the chosen methods, in the registry's order."""
        return [n for n, cb in self.method_checks.items() if cb.isChecked()]

    def set_methods(self, names: Iterable[str]) -> None:
        """Choose exactly ``names`` (unknown names are ignored)."""
        chosen = set(names)
        for n, cb in self.method_checks.items():
            cb.blockSignals(True)
            cb.setChecked(n in chosen)
            cb.blockSignals(False)
        self._methods_toggled()

    @property
    def match(self) -> QCheckBox | None:
        """The check box of the paired comparison (None if no method offers it)."""
        return next((b.match for b in self.rank_boxes.values() if b.match is not None), None)

    def _methods_toggled(self) -> None:
        self._update()
        self.methods_changed.emit(self.methods())

    def _update(self) -> None:
        """Enable exactly the controls a chosen method takes."""
        chosen = [ses.method_record(n) for n in self.methods()]
        uses_eps = any(m.tolerance is not None and not (
            m.name in self.rank_boxes and self.rank_boxes[m.name].fixed.isChecked())
            for m in chosen)
        for w in (self.eps_slider, self.eps_field, self.tolerance_label):
            w.setEnabled(uses_eps)
        for name, box in self.rank_boxes.items():
            box.setEnabled(name in self.methods())
        self.order_box.setEnabled(any(m.order_sensitive for m in chosen))
        self.run.setEnabled(bool(chosen))

    # ---- values ------------------------------------------------------------------------
    def eps(self) -> float:
        return float(self.eps_field.value())

    def set_eps(self, eps: float) -> None:
        self.eps_field.setValue(min(EPS_MAX, max(EPS_MIN, eps)))

    def _slider_moved(self, pos: int) -> None:
        eps = EPS_MIN * (EPS_MAX / EPS_MIN) ** (pos / SLIDER_STEPS)
        self.eps_field.blockSignals(True)
        self.eps_field.setValue(float(f"{eps:.3g}"))
        self.eps_field.blockSignals(False)

    def _field_changed(self, eps: float) -> None:
        pos = round(SLIDER_STEPS * math.log(eps / EPS_MIN) / math.log(EPS_MAX / EPS_MIN))
        self.eps_slider.blockSignals(True)
        self.eps_slider.setValue(pos)
        self.eps_slider.blockSignals(False)

    def order(self) -> tuple[str, ...]:
        return self.order_box.order()

    def set_order(self, order: Iterable[Any]) -> None:
        self.order_box.set_order(order)

    def specs(self) -> list[JobSpec]:
        """One :class:`JobSpec` per chosen method."""
        order: Any = "auto" if self.order_box.auto.isChecked() else self.order()
        if order == AXES:
            order = None
        storage: Storage = "float16" if self.half.isChecked() else "float32"
        out = []
        for name in self.methods():
            m = ses.method_record(name)
            box = self.rank_boxes.get(name)
            ranks = box.ranks() if box is not None else None
            match = bool(box is not None and box.match is not None and box.match.isChecked())
            out.append(JobSpec(name, eps=None if ranks is not None else self.eps(), ranks=ranks,
                               order=order if m.order_sensitive else None, storage=storage,
                               match=match))
        return out

    def state(self) -> dict[str, Any]:
        return {"methods": self.methods(), "eps": self.eps(), "order": list(self.order()),
                "auto": self.order_box.auto.isChecked(), "half": self.half.isChecked(),
                "ranks": {n: b.state() for n, b in self.rank_boxes.items()}}

    def restore(self, st: dict[str, Any]) -> None:
        try:
            chosen = st.get("methods", list(self.method_checks))
            if isinstance(st.get("method"), str):  # settings of an older version
                chosen = list(self.method_checks) if st["method"] == "both" else [st["method"]]
            self.set_methods([str(n) for n in chosen])
            self.set_eps(float(st.get("eps", ttcore.methods.DEFAULT_EPS)))
            self.set_order(st.get("order", AXES))
            self.order_box.auto.setChecked(bool(st.get("auto", False)))
            self.half.setChecked(bool(st.get("half", True)))
            ranks = st.get("ranks", {})
            for name, box in self.rank_boxes.items():
                if isinstance(ranks, dict) and isinstance(ranks.get(name), dict):
                    box.restore(ranks[name])
        except (TypeError, ValueError, AttributeError):
            pass  # a damaged settings entry: keep the defaults
        self._update()
