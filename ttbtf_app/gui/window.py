"""The main window: composes the views and panels, and nothing else.

Centre: the 3-D viewports (:mod:`.viewports`) above the Results / Error maps / Charts
tabs (:mod:`.results`, :mod:`.errormaps`, :mod:`.chartsview`). Docks: the dataset and
the direction pickers on the left, the compression settings and the jobs on the right.
The work behind them lives in :mod:`.controller` (opening, jobs) and :mod:`.display`
(what the views show); menus in :mod:`.actions`, exports in :mod:`.exports`.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from qtpy.QtCore import QByteArray, Qt, QTimer, Signal
from qtpy.QtGui import QCloseEvent, QDragEnterEvent, QDropEvent
from qtpy.QtWidgets import (
    QDockWidget,
    QFrame,
    QHBoxLayout,
    QMainWindow,
    QScrollArea,
    QSplitter,
    QStyle,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from ..session import Dataset, JobSpec
from . import dialogs
from .actions import Menus
from .chartsview import ChartsWidget
from .compression import CompressionPanel
from .controller import Controller
from .display import Display
from .errormaps import ErrorMapsWidget
from .exports import Exports
from .jobs import Job
from .jobsview import JobsPanel
from .panels import DatasetPanel
from .pickers import DirectionPicker
from .results import ResultsView
from .settings import Settings
from .viewports import ViewportsView

__all__ = ["MainWindow"]

log = logging.getLogger(__name__)

CLOSE_WAIT_MS = 15000
#: The smallest window in which every control keeps its minimum size (tests check it).
MIN_SIZE = (1280, 800)


def _scrolled(panel: QWidget) -> QScrollArea:
    """``panel`` in a scroll area no taller than the panel: the docks below get the rest of
    the height, and in a short window the panel scrolls instead of squeezing its controls
    (each registered method adds a ranks box to it)."""
    area = QScrollArea()
    area.setWidget(panel)
    area.setWidgetResizable(True)
    area.setFrameShape(QFrame.Shape.NoFrame)
    area.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
    bar = area.style().pixelMetric(QStyle.PixelMetric.PM_ScrollBarExtent)
    area.setMinimumWidth(panel.minimumSizeHint().width() + bar + 2)
    area.setMinimumHeight(min(160, panel.sizeHint().height()))
    area.setMaximumHeight(panel.sizeHint().height() + 2)
    return area


class MainWindow(QMainWindow):
    """The ttbtf desktop application window.

    Parameters
    ----------
    settings
        Settings wrapper (tests pass one on a temporary file).
    size
        Texels per side for the built-in and synthetic materials (default: from settings).

    Signals
    -------
    dataset_changed(), frame_shown(), angular_shown(), results_added(list), error_shown(str)
        For the status bar, scripts and tests.
    """

    dataset_changed = Signal()
    frame_shown = Signal()
    results_added = Signal(list)
    error_shown = Signal(str)
    angular_shown = Signal()

    def __init__(self, settings: Settings | None = None, size: int | None = None) -> None:
        super().__init__()
        self.settings = settings or Settings()
        self.setWindowTitle("ttbtf - BTF compression")
        self.setAcceptDrops(True)
        self._closed = False
        self._last_error = ""
        self.controller = Controller(self.settings, self)
        self._build(size or self.settings.get("data/size", 64, int))
        self.display = Display(self.viewports, self.results, self.error_maps, self.charts,
                               self.view_picker, self.light_picker, self)
        self.exports = Exports(self)
        self.menus = Menus(self)
        self._connect()
        self.setMinimumSize(*MIN_SIZE)
        self._restore()

    # ---- composition --------------------------------------------------------------------
    def _build(self, size: int) -> None:
        from ttcore.btf import bonn81

        split = QSplitter(Qt.Orientation.Vertical)
        self.viewports = ViewportsView(self.settings)
        split.addWidget(self.viewports)
        self.tabs = QTabWidget()
        self.results = ResultsView()
        self.tabs.addTab(self.results, "Results")
        self.error_maps = ErrorMapsWidget()
        self.tabs.addTab(self.error_maps, "Error maps")
        self.charts = ChartsWidget()
        self.tabs.addTab(self.charts, "Charts")
        split.addWidget(self.tabs)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        self.setCentralWidget(split)

        self.dataset_panel = DatasetPanel(size)
        self._dock("Dataset", self.dataset_panel, Qt.DockWidgetArea.LeftDockWidgetArea)
        d81 = bonn81()
        pick = QWidget()
        pl = QHBoxLayout(pick)
        pl.setContentsMargins(2, 2, 2, 2)
        self.view_picker = DirectionPicker("View", d81, colour="#1f77b4")
        self.light_picker = DirectionPicker("Light", d81, colour="#ff7f0e")
        pl.addWidget(self.view_picker)
        pl.addWidget(self.light_picker)
        pl.setAlignment(Qt.AlignmentFlag.AlignTop)
        self._dock("Directions", pick, Qt.DockWidgetArea.LeftDockWidgetArea)
        self.compression = CompressionPanel()
        comp = QWidget()  # the settings scroll; Run stays in sight below them
        cl = QVBoxLayout(comp)
        cl.setContentsMargins(0, 0, 0, 0)
        cl.addWidget(_scrolled(self.compression), 1)
        cl.addWidget(self.compression.run)
        self._dock("Compression", comp, Qt.DockWidgetArea.RightDockWidgetArea)
        c = self.controller
        self.jobs_panel = JobsPanel(c.jobs, others=(c.loader,))
        self._dock("Jobs", self.jobs_panel, Qt.DockWidgetArea.RightDockWidgetArea)
        self.statusBar().showMessage("Ready")

    def _dock(self, title: str, widget: QWidget, area: Qt.DockWidgetArea) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(f"dock-{title.lower()}")
        dock.setWidget(widget)
        dock.setToolTip(f"{title} panel (movable)")
        self.addDockWidget(area, dock)
        return dock

    def _connect(self) -> None:
        c, d, vp = self.controller, self.display, self.viewports
        status = self.statusBar()
        c.dataset_set.connect(self._dataset_set)
        c.results_added.connect(self._results_added)
        c.opened.connect(self.dataset_changed)
        c.recent_changed.connect(self.menus.fill_recent)
        c.message.connect(status.showMessage)
        c.failed.connect(self.report_error)
        d.failed.connect(self.report_error)
        d.status.connect(status.showMessage)
        d.frame_shown.connect(self.frame_shown)
        d.angular_shown.connect(self.angular_shown)
        vp.failed.connect(lambda t, m: self.report_error(t, m))
        vp.status.connect(status.showMessage)
        vp.scene_mode_changed.connect(self._scene_mode_changed)
        vp.mesh_changed.connect(d.mesh_changed)
        self.compression.run_requested.connect(self.run_jobs)
        self.compression.methods_changed.connect(vp.set_methods)
        self.results.export_requested.connect(self.exports.csv)

    def _dataset_set(self, ds: Dataset) -> None:
        self.dataset_panel.set_dataset(ds)
        self.view_picker.set_directions(ds.views)
        self.light_picker.set_directions(ds.lights)
        self.setWindowTitle(f"ttbtf - {ds.name}")
        self.display.reset(ds)

    def _results_added(self, results: list[Any]) -> None:
        self.display.add(results)
        self.results_added.emit(results)

    def _scene_mode_changed(self, on: bool) -> None:
        for p in (self.view_picker, self.light_picker):
            p.setEnabled(not on)
        self.display.scene_mode_changed(on)

    # ---- what the menus and panels ask for ----------------------------------------------
    @property
    def dataset(self) -> Dataset | None:
        return self.controller.dataset

    def open_dialog(self) -> None:
        path = dialogs.get_open_path(self, self.settings.last_folder())
        if path:
            self.open_path(path)

    def open_folder_dialog(self) -> None:
        path = dialogs.get_open_folder(self, self.settings.last_folder())
        if path:
            self.open_path(path)

    def open_default(self) -> Job:
        return self.controller.open_default(self.dataset_panel.size_spin.value())

    def open_synthetic(self, name: str) -> Job:
        return self.controller.open_synthetic(name, self.dataset_panel.size_spin.value())

    def open_path(self, path: str | os.PathLike[str]) -> Job:
        """Open a BTF or compressed file in the background; errors go to a dialog."""
        return self.controller.open_path(path)

    def run_jobs(self, specs: list[JobSpec] | None = None) -> list[Job]:
        """Queue compression jobs (default: from the compression panel)."""
        return self.controller.run(specs or self.compression.specs())

    def report_error(self, title: str, message: str, dialog: bool = True) -> None:
        self._last_error = f"{title}: {message}"
        log.warning("%s", self._last_error)
        if self._closed:
            return
        self.statusBar().showMessage(self._last_error.replace("\n", " "), 15000)
        self.error_shown.emit(self._last_error)
        if dialog:
            dialogs.show_error(self, title, message)

    # ---- settings -----------------------------------------------------------------------
    def _restore(self) -> None:
        s = self.settings
        geo = s.get_bytes("window/geometry")
        if geo is not None:
            self.restoreGeometry(geo)
        else:
            self.resize(1600, 1000)
        st = s.get_bytes("window/state")
        if st is not None:
            self.restoreState(st)
        self.compression.restore(s.get_json("compression", {}))
        self.viewports.restore(s)
        self.tabs.setCurrentIndex(s.get("view/tab", 0, int))
        self.view_picker.set_index(s.get("view/view", 0, int))
        self.light_picker.set_index(s.get("view/light", 0, int))

    def save_settings(self) -> None:
        s = self.settings
        s.set("window/geometry", QByteArray(self.saveGeometry()))
        s.set("window/state", QByteArray(self.saveState()))
        s.set_json("compression", self.compression.state())
        self.viewports.save(s)
        s.set("view/tab", self.tabs.currentIndex())
        s.set("view/view", self.view_picker.index())
        s.set("view/light", self.light_picker.index())
        s.set("data/size", self.dataset_panel.size_spin.value())
        s.sync()

    # ---- drag and drop, closing ---------------------------------------------------------
    def dragEnterEvent(self, event: QDragEnterEvent) -> None:  # noqa: N802
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event: QDropEvent) -> None:  # noqa: N802
        for url in event.mimeData().urls():
            if url.isLocalFile():
                self.open_path(url.toLocalFile())
                event.acceptProposedAction()
                return

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        active = self.controller.active()
        if active and not self._closed:
            if not dialogs.ask_yes_no(self, "Jobs are running",
                                      f"{len(active)} job(s) are still running or queued. "
                                      "Cancel them and quit?"):
                event.ignore()
                return
        self.shutdown()
        event.accept()

    def shutdown(self) -> None:
        """Cancel jobs, wait for workers (bounded), save settings, close the 3-D view."""
        if self._closed:
            return
        self._closed = True
        self.display.shutdown()
        self.controller.shutdown(CLOSE_WAIT_MS)
        for t in self.findChildren(QTimer):
            t.stop()
        try:
            self.save_settings()
        finally:
            self.viewports.close_view()
