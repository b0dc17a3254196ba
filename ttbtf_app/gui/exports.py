"""Everything the window saves: the compressed file, a slice, charts, error maps, a 3-D
screenshot and the results table. Each asks for a file name (a dialog tests patch) unless
given one; the suggested name and the file's metadata name the result (method and
settings) and the directions; the dialog's title says which result; failures are
reported, never half-written."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ttcore.images import write_image

from .. import session as ses
from . import dialogs
from .jobs import Job
from .results import write_csv

if TYPE_CHECKING:
    from .window import MainWindow

__all__ = ["Exports"]

log = logging.getLogger(__name__)


class Exports:
    """The window's exports (File menu), reading what the window shows."""

    def __init__(self, window: MainWindow) -> None:
        self.w = window

    def _suggest(self, name: str) -> str:
        return str(Path(self.w.settings.last_folder()) / name)

    def _base(self) -> str:
        ds = self.w.controller.dataset
        return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in
                       (ds.name if ds else "btf"))

    def _directions(self) -> str:
        return f"view {self.w.view_picker.index()}, light {self.w.light_picker.index()}"

    def compressed(self, path: str | None = None) -> Job | None:
        """Save the current result (the selected row, else the newest) as .ttbtf."""
        w = self.w
        r = w.display.current
        if r is None:
            w.report_error("Nothing to export", "Run a job or select a result first.")
            return None
        path = path or dialogs.get_save_path(
            w, self._suggest(f"{self._base()}-{r.file_stem()}.ttbtf"),
            f"Export compressed BTF: {r.describe()}", "Compressed BTF (*.ttbtf)")
        if not path:
            return None
        if not path.endswith(".ttbtf"):
            path += ".ttbtf"
        w.settings.remember_folder(path)
        return w.controller.save(path, r.compressed)

    def slice(self, path: str | None = None) -> None:
        """The current result's (or the original's) slice at the pickers' directions, as PNG
        (8-bit) or EXR, with what it is in the file name and the image metadata."""
        w = self.w
        ds = w.controller.dataset
        if ds is None:
            return
        v, l = w.view_picker.index(), w.light_picker.index()  # noqa: E741
        r = w.display.current
        if r is None and ds.btf is None:
            return
        stem = r.file_stem() if r is not None else "original"
        what = r.describe() if r is not None else "the original"
        path = path or dialogs.get_save_path(
            w, self._suggest(f"{self._base()}-{stem}-v{v}-l{l}.png"),
            f"Export slice: {what}, view {v}, light {l}", "PNG (*.png);;OpenEXR (*.exr)")
        meta = {"ImageDescription": f"{ds.name}: {what}; {self._directions()}",
                "ttbtf:method": r.method if r is not None else "original",
                "ttbtf:settings": r.settings_text() if r is not None else "",
                "ttbtf:view": str(v), "ttbtf:light": str(l)}

        btf = ds.btf

        def save(p: str) -> None:
            if r is not None:
                img = np.asarray(r.compressed.image(v, l), dtype=np.float32)
            elif btf is not None:
                img = ses.original_image(btf, v, l)
            else:  # checked above: nothing to export
                return
            write_image(p, img, ds.encoding, ds.peak, metadata=meta)

        self._save_with(save, path, "the slice", what)

    def _shown(self) -> str:
        rs = [r for r in self.w.display.shown_results().values() if r is not None]
        return "; ".join(r.describe() for r in rs) or "no result"

    def chart(self, path: str | None = None) -> None:
        recs = self.w.charts.records
        what = "; ".join(f"{r['label']} ({r['method']})" for r in recs) or "no result"
        path = path or dialogs.get_save_path(self.w, self._suggest(f"{self._base()}-charts.png"),
                                             "Export charts (300 dpi PNG or SVG)",
                                             "PNG (*.png);;SVG (*.svg)")
        meta = {"Title": f"ttbtf charts: {self._base()}", "Description": what}
        self._save_with(lambda p: self.w.charts.save(p, meta), path, "the charts",
                        f"{len(recs)} results")

    def error_maps(self, path: str | None = None) -> None:
        methods = "-".join(m for m, r in self.w.display.shown_results().items() if r)
        path = path or dialogs.get_save_path(
            self.w, self._suggest(f"{self._base()}-error-maps-{methods or 'none'}.png"),
            "Export error maps", "PNG (*.png);;SVG (*.svg)")
        meta = {"Title": f"ttbtf error maps: {self._base()}, {self._directions()}",
                "Description": self._shown()}
        self._save_with(lambda p: self.w.error_maps.save(p, meta), path, "the error maps")

    def screenshot(self, path: str | None = None) -> None:
        path = path or dialogs.get_save_path(self.w, self._suggest(f"{self._base()}-view.png"),
                                             "Save 3-D screenshot", "PNG (*.png)")
        self._save_with(self.w.viewports.scene.save_screenshot, path, "the screenshot")

    def csv(self, path: str | None = None) -> None:
        path = path or dialogs.get_save_path(self.w, self._suggest(f"{self._base()}-results.csv"),
                                             "Export results", "CSV (*.csv)")
        model = self.w.results.model
        self._save_with(lambda p: write_csv(p, model.records()), path, "the table")

    def _save_with(self, save: Callable[[str], Any], path: str | None, what: str,
                   which: str = "") -> None:
        """Run ``save(path)`` for a small synchronous export; failures go to a dialog."""
        if not path:
            return
        try:
            save(path)
        except (OSError, ValueError, RuntimeError) as exc:
            self.w.report_error(f"Cannot save {what}", f"{path}\n\n{exc}")
            return
        self.w.settings.remember_folder(path)
        self.w.statusBar().showMessage(f"Saved {path}" + (f" ({which})" if which else ""), 8000)
