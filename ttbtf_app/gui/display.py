"""What the views show: the chosen results, and the frames and error maps computed for them.

:class:`Display` keeps the :class:`~ttbtf_app.session.ViewState` (which result each
viewport shows and why, which one is current) and turns every change - a new dataset,
new results, a selection, another direction, a camera move in scene mode - into
background work (:mod:`ttbtf_app.frames`, :func:`ttbtf_app.session.angular_error`) whose
arrays it hands to the views on the GUI thread. Newer requests supersede older ones,
and until the newest picture arrives every view says it is being updated: nothing old
is shown as current.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from qtpy.QtCore import QObject, Signal

from .. import frames
from .. import session as ses
from ..frames import Frame
from ..session import Dataset, Result, ViewState
from .chartsview import ChartsWidget
from .errormaps import ErrorMapsWidget, MapRow
from .jobs import LatestTask
from .pickers import DirectionPicker
from .results import ResultsView
from .scene import INFO, ORIGINAL
from .viewports import ViewportsView

__all__ = ["ANGULAR_SAMPLE", "Display"]

log = logging.getLogger(__name__)

#: Texels the averaged angular error map samples.
ANGULAR_SAMPLE = 32


def slot_of(result: Result) -> str:
    """The viewport slot a result is shown in: its method's."""
    return result.method


def _direction(dirs: Any, i: int) -> str:
    """``"#7 (theta 30°, phi 0°)"`` (VTK's caption font has no Greek letters)."""
    return f"#{i} (theta {dirs.theta[i]:.0f}\u00b0, phi {dirs.phi[i]:.0f}\u00b0)"


class Display(QObject):
    """Feeds the viewports, the error maps and the charts from the open dataset's results.

    Signals
    -------
    frame_shown()
        A slice or scene frame reached the viewports.
    angular_shown()
        New angular error maps are drawn.
    failed(str, str, bool)
        (title, message, whether to show a dialog) of work that went wrong.
    status(str, int)
        A status-bar message and how long to show it (ms).
    """

    frame_shown = Signal()
    angular_shown = Signal()
    failed = Signal(str, str, bool)
    status = Signal(str, int)

    def __init__(self, viewports: ViewportsView, results: ResultsView,
                 error_maps: ErrorMapsWidget, charts: ChartsWidget, view: DirectionPicker,
                 light: DirectionPicker, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.viewports, self.results, self.error_maps, self.charts = (viewports, results,
                                                                      error_maps, charts)
        self.view_picker, self.light_picker = view, light
        self.dataset: Dataset | None = None
        self.state = ViewState(slot_of)
        self.state.clear(viewports.scene.methods)
        self.closed = False
        self.frame: Frame | None = None  # the frame on screen
        self.last_scene_frame: Frame | None = None
        self.frame_task = LatestTask(self)  # slices and scene frames: the newest wins
        self.angular_task = LatestTask(self)
        self._scene_renderer = frames.SceneRenderer()
        self._scene_request: Any = None  # what the latest scene frame was asked for
        self.frame_task.failed.connect(self._frame_failed)
        self.angular_task.failed.connect(self._angular_failed)
        self.angular_task.progress.connect(self.error_maps.set_busy)
        self.angular_task.dropped.connect(self._angular_dropped)
        results.selected.connect(self.select)
        error_maps.texel_clicked.connect(lambda x, y: self.request_angular())
        error_maps.average_toggled.connect(lambda _on: self.request_angular())
        error_maps.cancel_requested.connect(self.cancel_angular)
        view.changed.connect(lambda _i: self.request_frame())
        light.changed.connect(lambda _i: self.request_frame())
        viewports.frame_wanted.connect(self.request_frame)
        viewports.scene_frame_wanted.connect(self.request_scene_frame)
        viewports.scale_changed.connect(self._scale_changed)
        viewports.layouts_changed.connect(self._shown_changed)

    @property
    def scene(self) -> Any:
        return self.viewports.scene

    @property
    def current(self) -> Result | None:
        """The result exports and the table selection refer to."""
        return self.state.current

    @property
    def shared(self) -> bool:
        return self.viewports.shared_scale.isChecked()

    def shown_results(self) -> dict[str, Result | None]:
        """Method slot -> the result the viewports show, for the shown methods."""
        return {m: self.state.slots.get(m) for m in self.scene.shown_methods}

    # ---- what is shown ------------------------------------------------------------------
    def reset(self, ds: Dataset) -> None:
        """A new dataset: no results, blank pictures, frames for its original."""
        self.dataset = ds
        self.frame = None
        self.results.clear()
        self.state.clear(self.scene.methods)
        for slot in self.scene.slots:
            if slot != INFO:
                self.scene.set_texture(slot, None)
        self.scene.set_colour_bars([])
        self.charts.set_records([])
        self.error_maps.encoding = ds.encoding
        self.error_maps.texel = (ds.shape[0] // 2, ds.shape[1] // 2)
        self._methods_changed()
        self.request_frame()
        self.request_angular()

    def add(self, results: list[Result]) -> None:
        """New results: rows in the table, their slots in the viewports."""
        self.results.add(results)
        self.state.show(results)
        self.charts.set_records(self.results.model.records())
        self._methods_changed()
        self.request_frame()
        self.request_angular()

    def select(self, chosen: list[Result]) -> None:
        """Rows chosen in the table: each shows in its slot, the last one is current."""
        self.state.show(chosen, current=chosen[-1], why=ses.SELECTED)
        self.charts.set_records(self.results.model.records(), [r.id for r in chosen])
        self._methods_changed()
        self.request_frame()
        self.request_angular()

    def _shown_changed(self) -> None:
        """Other methods chosen: their pictures, maps and rows in the error maps tab."""
        self._methods_changed()
        self.request_frame()
        self.request_angular()

    def _methods_changed(self) -> None:
        """The error maps tab follows the shown methods that have a result."""
        rows = []
        for m, r in self.shown_results().items():
            if r is not None:
                rows.append(MapRow(m, f"{r.record()['label']} ({r.settings_text()})",
                                   self.results.model.colour_of(r) or self.scene.colours[m]))
        self.error_maps.set_rows(rows)

    # ---- frames ---------------------------------------------------------------------------
    def request_frame(self) -> None:
        """Decode the current slice (or scene frame) in a worker; mark the pictures stale."""
        if self.dataset is None or self.closed:
            return
        if self.scene.scene_mode:
            self.request_scene_frame()
            return
        ds = self.dataset
        args = (ds.btf, self.shown_results(), ds.encoding, ds.peak, self.view_picker.index(),
                self.light_picker.index(), self.shared)
        self._mark_stale()
        self.frame_task.request(lambda _stale: frames.slice_frame(*args), self._show_frame)

    def _mark_stale(self, spatial: bool = True) -> None:
        """The pictures are being replaced, and the per-texel error maps too when a slice
        is coming (scene frames make none: the maps shown stay those of their note's slice,
        also when a slice still on its way is superseded by a scene frame)."""
        if not self.scene.stale:
            self.scene.set_stale(True)
            self.scene.render()
        self.error_maps.mark_stale("spatial", spatial)

    def _show_frame(self, frame: Frame) -> None:
        if self.closed or self.scene.scene_mode:
            return
        self._upload(frame)
        cur = {m: e for m, e in frame.errors.items()}
        v, l = frame.v, frame.l  # noqa: E741
        self.error_maps.set_spatial(cur, f"the slice at view {v}, light {l}")
        self.frame_shown.emit()

    def request_scene_frame(self) -> None:
        """Render the scene for the original and the shown results in a worker."""
        scene = self.scene
        if self.dataset is None or self.closed or not scene.scene_mode:
            return
        from ttcore.render import Light

        ds = self.dataset
        sources: dict[str, Any] = {}
        if ds.btf is not None:
            sources[ORIGINAL] = ds.btf.data
        for slot, r in self.shown_results().items():
            if r is not None:
                sources[slot] = r.compressed.decoder
        camera = scene.camera_state()
        light = Light.from_angles(*self.viewports.light())
        options = self.viewports.scene_options()
        mesh, key = scene.source_mesh, self.viewports.mesh_key()
        what = (id(ds), tuple((s, id(v)) for s, v in sources.items()), camera, light, options,
                key, self.shared)
        if what == self._scene_request and self.frame_task.busy:
            return  # the same frame is already on its way (e.g. a camera event without a move)
        self._scene_request = what
        renderer = self._scene_renderer
        args = (mesh, key, sources, camera, light, ds.views, ds.lights, ds.encoding, ds.peak,
                options, self.shared)
        self._mark_stale(spatial=False)  # the per-texel maps stay the pickers' slice's
        self.frame_task.request(lambda stale: renderer.frame(*args, stale=stale),
                                self._show_scene_frame)

    def _show_scene_frame(self, frame: Frame) -> None:
        if self.closed or not self.scene.scene_mode:
            return
        self._upload(frame)
        self.last_scene_frame = frame
        if frame.summary:
            self.status.emit(f"Scene: {frame.summary}", 8000)
        self.frame_shown.emit()

    def _upload(self, frame: Frame) -> None:
        """The GUI thread's part of a frame: hand the images to VTK, caption, render."""
        self.frame = frame
        scene = self.scene
        for slot in scene.slots:
            if slot != INFO:
                scene.set_texture(slot, frame.rgb.get(slot), self._caption(slot, frame))
        for m, r in self.shown_results().items():
            colour = None if r is None else self.results.model.colour_of(r)
            scene.set_colour(m, colour)
            scene.set_colour(frames.error_slot(m), colour)
        self._colour_bars(frame)
        scene.set_caption(INFO, self._info(frame))
        scene.set_stale(False)
        scene.render()

    def _colour_bars(self, frame: Frame) -> None:
        """One bar in the info cell either way: the shared scale in the error's unit, or -
        each map on its own scale - in percent of a map's top, which its caption states
        (one bar per method did not fit under the info text in a small window)."""
        shown = [m for m in self.scene.shown_methods if m in frame.errors]
        unit = self.error_maps.unit(short=True)
        if not shown:
            bars: list[tuple[str, float]] = []
        elif frame.scale.shared:
            bars = [(f"{unit}\nall methods", frame.scale.of(shown[0]))]
        else:
            bars = [("% of each map's top\n(the tops: in the captions)", 100.0)]
        self.scene.set_colour_bars(bars)

    def _caption(self, slot: str, frame: Frame) -> str:
        """What a viewport shows below its title: which result, made how, how good."""
        stats = frame.stats.get(slot)
        if stats is None:
            cost = ""
        elif self._decodes(frame) is not None:  # the info cell states the count once
            cost = f"\ndecoded in {stats['ms']:.0f} ms"
        else:
            cost = f"\n{stats['decodes']:,} texel decodes, {stats['ms']:.0f} ms"
        if slot == ORIGINAL:
            if self.dataset is not None and self.dataset.btf is None:
                return "(compressed file: no original)"
            return f"{self.dataset.name if self.dataset else ''}{cost}"
        method = frames.method_of(slot)
        r = self.state.slots.get(method or slot)
        if r is None:
            return "(no result yet)"
        if method is not None:
            if method not in frame.errors:
                return "(needs the original)"
            scale = "shared" if frame.scale.shared else "own"
            return (f"{r.record()['label']} vs original\n"
                    f"RMS 0 - {frame.scale.of(method):.3g} ({scale} scale)")
        rec = r.record()
        name = "" if rec["label"] in self.scene.titles.get(slot, "") else f"{rec['label']}: "
        why = self.state.why.get(slot, ses.NEWEST)
        return f"{name}{r.settings_text()}\n{r.summary_text()} ({why}){cost}"

    @staticmethod
    def _decodes(frame: Frame) -> int | None:
        """The texel decodes of every viewport of a scene frame, when they are the same
        (they decode one plan: the texels the camera sees), else None."""
        counts = {int(s["decodes"]) for k, s in frame.stats.items() if k != "plan"}
        return counts.pop() if len(counts) == 1 else None

    def _info(self, frame: Frame) -> str:
        ds = self.dataset
        if ds is None:
            return ""
        if self.scene.scene_mode:
            az, el = self.viewports.light()
            opts = self.viewports.scene_options()
            n = self._decodes(frame)
            each = "" if n is None else f"\n{n:,} texel decodes in every viewport"
            what = (f"Scene: light az {az:.0f}\u00b0, el {el:.0f}\u00b0, fill "
                    f"{100 * opts.fill:.0f}%\n{opts.mode} directions{each}\nthe whole "
                    f"frame (plan, every viewport, errors) {frame.ms:.0f} ms")
        else:
            what = (f"Slice at view {_direction(ds.views, int(frame.v or 0))}\n"
                    f"light {_direction(ds.lights, int(frame.l or 0))}")
        scale = "one scale, all methods" if frame.scale.shared else "one scale per map"
        return f"{what}\nError maps: {scale}"

    def _frame_failed(self, message: str) -> None:
        self.scene.set_stale(False)
        self.scene.render()
        title = "Cannot render the scene" if self.scene.scene_mode else "Cannot show the slice"
        self.failed.emit(title, message, not self.scene.scene_mode)

    def _scale_changed(self, shared: bool) -> None:
        """Recolour the error maps on the other scale (no decoding)."""
        self.error_maps.set_shared(shared)
        if self.frame is not None:
            self.frame.recolour(shared)
            self._upload(self.frame)

    def scene_mode_changed(self, on: bool) -> None:
        if not on:
            self.frame_task.cancel()
        # the per-texel maps stay the pickers' slice, and the pickers are off in scene mode
        self.error_maps.set_spatial_hint(" (the direction pickers' slice: leave scene mode "
                                         "to choose another)" if on else "")
        self.request_frame()

    def mesh_changed(self) -> None:
        """A new mesh in scene mode: the atlases of the old one do not fit it."""
        if self.scene.scene_mode and self.dataset is not None:
            for slot in self.scene.slots:
                if slot != INFO:
                    self.scene.set_texture(slot, None, "")
            self.request_scene_frame()

    # ---- angular error ---------------------------------------------------------------------
    def request_angular(self) -> None:
        """Each shown result's error over all (view, light) pairs, at the clicked texel or
        averaged over a sample of texels, with progress and Cancel."""
        if self.closed:
            return
        ds = self.dataset
        todo = {m: r for m, r in self.shown_results().items() if r is not None}
        if ds is None or ds.btf is None or not todo:
            self.error_maps.set_angular({}, "needs a result and the original")
            self.error_maps.set_busy(None)
            return
        btf = ds.btf
        if self.error_maps.average.isChecked():
            texels = ses.sample_texels(ds.shape, ANGULAR_SAMPLE)
            what = f"averaged over {len(texels)} random texels"
        else:
            x, y = self.error_maps.texel
            x, y = min(max(x, 0), ds.shape[0] - 1), min(max(y, 0), ds.shape[1] - 1)
            texels = np.array([[x, y]])
            what = f"texel ({x}, {y})"

        def work(progress: Any) -> dict[str, np.ndarray]:
            from ttcore.progress import scaled

            out = {}
            for k, (m, r) in enumerate(todo.items()):
                share = scaled(progress, k / len(todo), (k + 1) / len(todo))
                out[m] = ses.angular_error(btf, r.compressed, texels, progress=share)
            return out

        def done(maps: dict[str, np.ndarray]) -> None:
            self.error_maps.set_busy(None)
            self.error_maps.set_angular(maps, what)
            self.angular_shown.emit()

        self.error_maps.mark_stale("angular")
        self.error_maps.set_busy(0.0, f"{what}: starting")
        self.angular_task.request(work, done, progress=True)

    def cancel_angular(self) -> None:
        self.angular_task.cancel()
        self.error_maps.set_busy(None)
        self.status.emit("Angular maps cancelled: the ones shown are older", 5000)

    def _angular_dropped(self) -> None:
        if not self.angular_task.busy:
            self.error_maps.set_busy(None)

    def _angular_failed(self, message: str) -> None:
        self.error_maps.set_busy(None)
        self.failed.emit("Cannot compute the angular error", message, True)

    def shutdown(self) -> None:
        self.closed = True
        self.frame_task.cancel()
        self.angular_task.cancel()
