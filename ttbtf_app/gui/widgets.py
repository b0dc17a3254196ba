"""Small Qt building blocks the views share: a button with its tooltip and action, a
progress bar in thousandths, a scroll area around one widget."""

from __future__ import annotations

from typing import Any

from qtpy.QtWidgets import QFrame, QProgressBar, QPushButton, QScrollArea, QWidget

__all__ = ["PROGRESS_STEPS", "button", "progress_bar", "scroll_area", "set_progress"]

#: A progress bar's range: a fraction of the work shown to a tenth of a percent.
PROGRESS_STEPS = 1000


def button(text: str, tip: str, action: Any = None) -> QPushButton:
    """A push button with a tooltip; ``action`` (a callable or a signal) runs on a click."""
    b = QPushButton(text)
    b.setToolTip(tip)
    if action is not None:
        b.clicked.connect(action)
    return b


def progress_bar(tip: str) -> QProgressBar:
    """A progress bar over :data:`PROGRESS_STEPS` steps (see :func:`set_progress`)."""
    bar = QProgressBar()
    bar.setRange(0, PROGRESS_STEPS)
    bar.setToolTip(tip)
    return bar


def set_progress(bar: QProgressBar, fraction: float) -> None:
    """Show ``fraction`` (0 to 1) of the work done on a :func:`progress_bar`."""
    bar.setValue(int(PROGRESS_STEPS * fraction))


def scroll_area(widget: QWidget, *, frame: bool = True) -> QScrollArea:
    """``widget`` in a scroll area that resizes it to the area (it scrolls once the area is
    smaller than the widget's minimum size); ``frame=False``: no frame around it."""
    area = QScrollArea()
    area.setWidgetResizable(True)
    if not frame:
        area.setFrameShape(QFrame.Shape.NoFrame)
    area.setWidget(widget)
    return area
