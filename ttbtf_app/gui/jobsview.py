"""The Jobs panel: one row per job with its progress, time taken and left, and Cancel.

Running and queued jobs stay on top (in the order they will run), finished ones follow,
newest first; the list scrolls to a job when it is added, so the newest work is always
in sight. A job shows one remaining-time estimate (tqdm-style, see
:meth:`~ttbtf_app.gui.jobs.Job.eta`), its elapsed time, and "cancelling..." from the
click until the work has stopped.
"""

from __future__ import annotations

from qtpy.QtCore import QTimer
from qtpy.QtWidgets import QFrame, QGridLayout, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from .jobs import CANCELLED, DONE, FAILED, QUEUED, RUNNING, Job, JobManager, format_seconds
from .widgets import button, progress_bar, scroll_area, set_progress

__all__ = ["JobsPanel", "status_text"]

_COLOURS = {FAILED: "#b00020", CANCELLED: "#777777", DONE: "#2e7d32"}


def status_text(job: Job) -> str:
    """The one status line of a job (what it does, how long it took or will take)."""
    if job.cancelling:
        text = f"cancelling... (stops at its next step; {format_seconds(job.elapsed)} elapsed)"
    elif job.state == RUNNING:
        eta = job.eta()
        left = "" if eta is None else f", about {format_seconds(eta)} left"
        text = f"{job.message} ({format_seconds(job.elapsed)} elapsed{left})"
    else:
        text = job.message
    if job.warnings:
        text += "\n" + "\n".join(job.warnings[-3:])
    return text


class _JobRow(QFrame):
    def __init__(self, job: Job, manager: JobManager, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.job = job
        self.setFrameShape(QFrame.Shape.StyledPanel)
        lay = QGridLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        self.title = QLabel(job.title)
        self.title.setToolTip(job.title)
        self.title.setWordWrap(True)
        self.bar = progress_bar("Progress of this job")
        self.bar.setTextVisible(True)
        self.status = QLabel()
        self.status.setWordWrap(True)
        self.cancel = button("Cancel", "Stop this job; it leaves no result and no file",
                             lambda: manager.cancel(job))
        lay.addWidget(self.title, 0, 0, 1, 2)
        lay.addWidget(self.bar, 1, 0)
        lay.addWidget(self.cancel, 1, 1)
        lay.addWidget(self.status, 2, 0, 1, 2)
        job.changed.connect(self.refresh)
        self.refresh()

    def refresh(self) -> None:
        job = self.job
        set_progress(self.bar, job.fraction)
        self.bar.setFormat("cancelling..." if job.cancelling else f"{100 * job.fraction:.0f}%")
        text = status_text(job)
        self.status.setText(text)
        self.status.setToolTip(text)
        colour = _COLOURS.get(job.state, "#777777" if job.cancelling else "")
        if job.warnings and job.state == DONE:
            colour = "#b26a00"
        self.status.setStyleSheet(f"color: {colour}" if colour else "")
        self.cancel.setEnabled(job.active and not job.cancelling)


class JobsPanel(QWidget):
    """One row per job: title, progress bar, status with elapsed and remaining time, Cancel."""

    def __init__(self, manager: JobManager, parent: QWidget | None = None,
                 others: tuple[JobManager, ...] = ()) -> None:
        super().__init__(parent)
        self.manager = manager
        self.managers = (manager, *others)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        self._rows_host = QWidget()
        self._rows = QVBoxLayout(self._rows_host)
        self._rows.setContentsMargins(0, 0, 0, 0)
        self._rows.addStretch(1)
        self.area = scroll_area(self._rows_host)
        lay.addWidget(self.area, 1)
        bottom = QHBoxLayout()
        self.cancel_all = button("Cancel all", "Cancel every queued and running job (Ctrl+.)",
                                 self._cancel_all)
        self.clear = button("Clear finished", "Remove finished, failed and cancelled jobs from "
                            "this list", self.clear_finished)
        bottom.addWidget(self.cancel_all)
        bottom.addWidget(self.clear)
        lay.addLayout(bottom)
        self.rows: list[_JobRow] = []  # in the order shown, top first
        self._seq: dict[int, int] = {}  # id(job) -> submission number
        self.timer = QTimer(self)
        self.timer.setInterval(500)
        self.timer.timeout.connect(self._tick)
        for m in self.managers:
            m.added.connect(lambda job, m=m: self._added(job, m))
            m.finished.connect(lambda _job: self._finished())

    def _added(self, job: Job, manager: JobManager) -> None:
        row = _JobRow(job, manager)
        self._seq[id(job)] = len(self._seq)
        job.changed.connect(self._reorder)
        self.rows.append(row)
        self._reorder()
        self.area.ensureWidgetVisible(row)
        QTimer.singleShot(0, lambda: self._show(row))  # once the layout has its geometry
        if not self.timer.isActive():
            self.timer.start()

    def _show(self, row: _JobRow) -> None:
        if row in self.rows:
            self.area.ensureWidgetVisible(row)

    def _key(self, row: _JobRow) -> tuple[int, int]:
        """Running first, then queued in the order they will run, then finished, newest
        first."""
        job, seq = row.job, self._seq[id(row.job)]
        if job.state == RUNNING:
            return (0, seq)
        if job.state == QUEUED:
            return (1, seq)
        return (2, -seq)

    def _reorder(self) -> None:
        order = sorted(self.rows, key=self._key)
        if order == self.rows and all(self._rows.indexOf(r) == k for k, r in enumerate(order)):
            return
        self.rows = order
        for k, row in enumerate(order):
            self._rows.removeWidget(row)
            self._rows.insertWidget(k, row)

    def _finished(self) -> None:
        self._tick()
        self._reorder()

    def _tick(self) -> None:
        for row in self.rows:
            if row.job.state == RUNNING:
                row.refresh()
        if not any(m.active() for m in self.managers):
            self.timer.stop()

    def _cancel_all(self) -> None:
        for m in self.managers:
            m.cancel_all()

    def clear_finished(self) -> None:
        for row in [r for r in self.rows if not r.job.active]:
            self.rows.remove(row)
            self._seq.pop(id(row.job), None)
            row.setParent(None)
            row.deleteLater()
        for m in self.managers:
            m.clear_finished()
