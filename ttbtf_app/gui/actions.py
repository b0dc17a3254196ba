"""The window's menus and keyboard shortcuts (File, Jobs, View)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING, Any

from qtpy.QtGui import QAction, QKeySequence
from qtpy.QtWidgets import QDockWidget, QMenu

from .. import session as ses

if TYPE_CHECKING:
    from .window import MainWindow

__all__ = ["Menus"]

log = logging.getLogger(__name__)

#: Scene-mode light steps: (text, shortcut, degrees of azimuth, degrees of elevation).
LIGHT_STEPS = (("Light &left", "Alt+Left", -15, 0), ("Light &right", "Alt+Right", 15, 0),
               ("Light &up", "Alt+Up", 0, 5), ("Light &down", "Alt+Down", 0, -5))


class Menus:
    """Builds the menu bar of ``window`` and keeps the menus that change (recent files)."""

    def __init__(self, window: MainWindow) -> None:
        self.w = window
        mb = window.menuBar()
        self.file = mb.addMenu("&File")
        self.jobs = mb.addMenu("&Jobs")
        self.view = mb.addMenu("&View")
        self._file_menu(self.file)
        self._jobs_menu(self.jobs)
        self._view_menu(self.view)
        for menu in (self.file, self.jobs, self.view):
            menu.setToolTipsVisible(True)

    def action(self, menu: QMenu, text: str, slot: Callable[[], Any], shortcut: Any = None,
               tip: str = "") -> QAction:
        act = QAction(text, self.w)
        if shortcut is not None:
            act.setShortcut(QKeySequence(shortcut))
        act.setToolTip(tip or text)
        act.setStatusTip(tip or text)
        act.triggered.connect(lambda _checked=False: slot())
        menu.addAction(act)
        return act

    def _file_menu(self, f: QMenu) -> None:
        w, K, ex = self.w, QKeySequence.StandardKey, self.w.exports
        self.action(f, "&Open...", w.open_dialog, K.Open, "Open a BTF zip or a .ttbtf file")
        self.action(f, "Open &folder...", w.open_folder_dialog, None,
                    "Open an unpacked UBO2003 folder or an image stack")
        self.action(f, "Open &default material", w.open_default, "Ctrl+D",
                    "Open the built-in synthetic material")
        self.library = f.addMenu("Synthetic &library")
        self.library.setToolTipsVisible(True)
        try:
            for name in ses.materials():
                self.action(self.library, name, partial(w.open_synthetic, name), None,
                            f"Generate the synthetic material '{name}'")
        except Exception as exc:  # the library is optional for the window to work
            log.warning("no synthetic library: %s", exc)
        self.recent = f.addMenu("&Recent files")
        self.fill_recent()
        f.addSeparator()
        self.action(f, "Export &compressed file...", ex.compressed, K.Save,
                    "Save the selected result as a .ttbtf file")
        self.action(f, "Export &slice image...", ex.slice, "Ctrl+E",
                    "Save the current (x, y, c) slice of the selected result as PNG or EXR")
        self.action(f, "Export c&hart...", ex.chart, None, "Save the charts as PNG or SVG")
        self.action(f, "Export error &maps...", ex.error_maps, None,
                    "Save the error maps as PNG or SVG")
        self.action(f, "Save 3-D &screenshot...", ex.screenshot, "Ctrl+Shift+S",
                    "Save what the 3-D view shows as PNG")
        self.action(f, "Export results &CSV...", ex.csv, None, "Save the table as CSV")
        f.addSeparator()
        self.action(f, "&Quit", w.close, K.Quit, "Close the window")

    def _jobs_menu(self, j: QMenu) -> None:
        w = self.w
        self.action(j, "&Run", w.run_jobs, "Ctrl+R", "Queue jobs with the panel's settings")
        self.action(j, "&Cancel all", w.controller.jobs.cancel_all, "Ctrl+.", "Cancel every job")

    def _view_menu(self, v: QMenu) -> None:
        vp = self.w.viewports
        self._layouts_end = v.addSeparator()
        self._layout_actions: list[QAction] = []
        self.fill_layouts()
        vp.layouts_changed.connect(self.fill_layouts)
        self.action(v, "&Scene mode", lambda: vp.set_scene_mode(not vp.scene.scene_mode),
                    "Ctrl+M", "Render the BTF per texel on the mesh, or show one slice")
        for text, key, da, de in LIGHT_STEPS:
            self.action(v, text, partial(vp.move_light, da, de), key,
                        f"Scene mode: move the light ({text.replace('&', '').lower()})")
        v.addSeparator()
        for dock in self.w.findChildren(QDockWidget):
            v.addAction(dock.toggleViewAction())

    def fill_layouts(self) -> None:
        """One action per layout the viewports offer (Ctrl+1 side by side, Ctrl+2...)."""
        for act in self._layout_actions:
            self.view.removeAction(act)
            act.deleteLater()
        combo = self.w.viewports.layout_combo
        self._layout_actions = []
        for k in range(min(combo.count(), 9)):
            act = QAction(combo.itemText(k), self.w)
            act.setShortcut(QKeySequence(f"Ctrl+{k + 1}"))
            act.setToolTip(f"3-D layout: {combo.itemText(k)}")
            act.setStatusTip(act.toolTip())
            act.triggered.connect(lambda _checked=False, k=k: combo.setCurrentIndex(k))
            self.view.insertAction(self._layouts_end, act)
            self._layout_actions.append(act)

    def fill_recent(self) -> None:
        self.recent.clear()
        files = self.w.settings.recent_files()
        for path in files:
            self.action(self.recent, path, partial(self.w.open_path, path), None,
                        f"Open {path}")
        self.recent.setEnabled(bool(files))
