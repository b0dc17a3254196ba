"""What each view states and when it says it is out of date (issue 20), driven as a user would.

Every test runs the real window under Xvfb and waits on signals; the work a test must
catch in the middle (a job, a frame, the angular maps) is held at a gate the test opens.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from conftest import TIMEOUT
from qtpy.QtCore import Qt

from ttbtf_app.frames import error_slot
from ttbtf_app.gui.jobs import CANCELLED, DONE, QUEUED, RUNNING
from ttbtf_app.gui.scene import INFO, STALE_TEXT


def run(qtbot, w, methods, eps=None):
    """Queue one job per method with the panel and wait until its rows are in the table."""
    rows = w.results.model.rowCount()
    w.compression.set_methods(methods)
    if eps is not None:
        w.compression.set_eps(eps)
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        jobs = w.run_jobs()
        qtbot.waitUntil(lambda: not w.controller.jobs.active(), timeout=TIMEOUT)
    assert w.results.model.rowCount() == rows + len(jobs)
    qtbot.waitUntil(lambda: not w.display.frame_task.busy, timeout=TIMEOUT)
    return jobs


class Held:
    """A function held at its first call until released (the worker blocks, not the GUI)."""

    def __init__(self, fn):
        self.fn, self.entered, self.release, self.calls = fn, threading.Event(), \
            threading.Event(), 0

    def __call__(self, *a, **k):
        self.calls += 1
        if self.calls == 1:
            self.entered.set()
            self.release.wait(30)
        return self.fn(*a, **k)


def test_job_list_keeps_running_and_queued_on_top_and_says_cancelling(qtbot, loaded, gate):
    w = loaded
    panel = w.jobs_panel
    w.compression.set_methods(["tt", "tucker"])
    first, second = w.run_jobs()
    qtbot.waitUntil(gate.entered.is_set, timeout=TIMEOUT)
    assert (first.state, second.state) == (RUNNING, QUEUED)
    # running, then queued, then the finished opening of the material
    assert [r.job for r in panel.rows[:2]] == [first, second]
    assert panel.rows[-1].job.kind == "load" and panel.rows[-1].job.state == DONE
    newest = panel.rows[1]
    qtbot.waitUntil(lambda: not newest.visibleRegion().isEmpty(), timeout=TIMEOUT)
    row = panel.rows[0]
    qtbot.mouseClick(row.cancel, Qt.MouseButton.LeftButton)
    # at once, before the work reaches its next step
    assert row.status.text().startswith("cancelling...") and not row.cancel.isEnabled()
    assert row.bar.format() == "cancelling..."
    gate.release.set()
    qtbot.waitUntil(lambda: second.state == DONE, timeout=TIMEOUT)
    assert first.state == CANCELLED and row.status.text().startswith("cancelled after")
    # finished ones follow, newest first; each says how long it took
    assert [r.job for r in panel.rows[:2]] == [second, first]
    assert panel.rows[0].status.text().startswith("done in ")


def test_a_job_the_same_as_one_queued_or_running_is_not_queued_again(qtbot, loaded, gate):
    """A new mode order with N-SVD ticked too: the TT runs in the new order, the Tucker
    (order-invariant: the same job) is not queued a second time, and the status bar says so."""
    w = loaded
    w.compression.set_methods(["tt", "tucker"])
    first = w.run_jobs()
    qtbot.waitUntil(gate.entered.is_set, timeout=TIMEOUT)
    w.compression.set_order(list("lxycv"))
    again = w.run_jobs()
    assert [j.title for j in again] == ["TT eps 0.05, order lxycv"]
    assert "not again: Tucker eps 0.05" in w.statusBar().currentMessage()
    for job in [*first, *again]:
        w.controller.jobs.cancel(job)
    gate.release.set()
    qtbot.waitUntil(lambda: not w.controller.jobs.active(), timeout=TIMEOUT)


def test_a_job_has_one_tqdm_style_estimate(qtbot, monkeypatch):
    from ttbtf_app.gui import jobs
    from ttbtf_app.gui.jobsview import status_text

    clock = [100.0]
    monkeypatch.setattr(jobs.time, "perf_counter", lambda: clock[0])
    job = jobs.Job("TT eps 0.05", lambda progress: None)
    job.state, job.started_at, job._last = RUNNING, 100.0, (0.0, 100.0)
    for t, f in ((102.0, 0.1), (104.0, 0.2)):  # a steady 5 % per second
        clock[0] = t
        job._on_yielded((f, "TT-SVD step 2 of 4 (ETA 9s)"))
    assert job.eta() == pytest.approx(16.0)  # 80 % left at 5 % per second
    clock[0] = 106.0
    assert job.eta() == pytest.approx(14.0)  # counts down between reports
    text = status_text(job)
    assert text == "TT-SVD step 2 of 4 (6.0 s elapsed, about 14.0 s left)"  # one estimate
    assert job.message == "TT-SVD step 2 of 4"  # ttcore's own ETA is dropped


def test_a_stale_overlay_shows_while_a_frame_recomputes(qtbot, loaded, monkeypatch):
    from ttbtf_app import frames

    w = loaded
    scene = w.viewports.scene
    assert not scene.stale and scene.overlay("original") is None
    held = Held(frames.slice_frame)
    monkeypatch.setattr(frames, "slice_frame", held)
    qtbot.mouseClick(w.light_picker, Qt.MouseButton.LeftButton,
                     pos=w.light_picker.point_of(40).toPoint())
    qtbot.waitUntil(held.entered.is_set, timeout=TIMEOUT)
    # the old picture is still there, marked as such
    assert scene.stale and scene.overlay("original") == STALE_TEXT
    assert scene.texture_image("original") is not None
    assert "spatial" in w.error_maps.stale
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        held.release.set()
    assert not scene.stale and scene.overlay("original") is None
    assert "light #40" in scene.caption(INFO)


def test_order_invariant_methods_state_what_they_factorise_not_an_order(qtbot, loaded):
    w = loaded
    scene = w.viewports.scene
    jobs = run(qtbot, w, ["tt", "tucker", "pca"], eps=0.1)
    titles = {j.title.split()[0]: j.title for j in jobs}
    assert ", order xycvl" in titles["TT"]
    assert "order" not in titles["Tucker"] and "order" not in titles["PCA"]
    pca, tucker = scene.caption("pca"), scene.caption("tucker")
    assert "eps 0.1, SVD of (x,y,c) x (v,l)" in pca and "order" not in pca
    assert "eps 0.1, order-invariant" in tucker and "order xycvl" not in tucker
    assert "eps 0.1, order xycvl" in scene.caption("tt")
    layouts = {r["method"]: r["layout"] for r in w.results.model.records()}
    assert layouts == {"tt": "xycvl", "tucker": "any", "pca": "xyc|vl"}


def test_captions_state_what_each_viewport_shows_and_follow_the_selection(qtbot, loaded):
    from ttbtf_app.gui.viewports import platform_pixels

    w = loaded
    scene = w.viewports.scene
    run(qtbot, w, ["tt"], eps=0.05)
    run(qtbot, w, ["tt"], eps=0.1)
    newest = scene.caption("tt")
    assert newest.startswith("TT\n") and "eps 0.1, order xycvl" in newest
    assert "(newest)" in newest and "KB" in newest and "dB" in newest
    assert "TT vs original" in scene.caption(error_slot("tt"))
    assert w.dataset.name in scene.caption("original")
    assert "view #" in scene.caption(INFO) and "light #" in scene.caption(INFO)
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        w.results.table.selectRow(0)
    chosen = scene.caption("tt")
    assert "eps 0.05" in chosen and "(selected row)" in chosen and chosen != newest
    assert w.display.current is w.results.model.result(0)
    assert scene.renderer.text_size(scene.slots.index("tt")) == platform_pixels()


def test_a_result_has_one_colour_in_its_caption_its_swatch_and_its_chart(qtbot, loaded):
    from matplotlib.colors import to_rgb
    from qtpy.QtCore import Qt as QtNs

    from ttbtf_app import session

    w = loaded
    scene, model = w.viewports.scene, w.results.model
    run(qtbot, w, ["tt"], eps=0.05)
    run(qtbot, w, ["tt"], eps=0.1)
    first, second = model.result(0), model.result(1)
    # the method's first result wears the method's colour, a later one a colour of its own
    assert model.colour_of(first) == session.method_colour("tt")
    assert model.colour_of(second) not in (session.method_colour(m.name)
                                           for m in session.listed_methods())

    def caption_rgb(slot):
        return scene.renderer.text_colour(scene.slots.index(slot))

    for row, r in ((1, second), (0, first)):
        if row == 0:
            with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
                w.results.table.selectRow(0)
        want = to_rgb(model.colour_of(r))
        assert caption_rgb("tt") == pytest.approx(want)
        assert caption_rgb(error_slot("tt")) == pytest.approx(want)
        swatch = model.data(model.index(row, 0), QtNs.ItemDataRole.DecorationRole)
        assert to_rgb(swatch.name()) == pytest.approx(want)
    # and in the charts: each result's bond-rank line drawn in its swatch's colour
    charted = {rec["id"]: rec["colour"] for rec in w.charts.records}
    assert charted == {first.id: model.colour_of(first), second.id: model.colour_of(second)}
    lines = {to_rgb(ln.get_color()) for ln in w.charts.ax_ranks.get_lines()}
    assert lines == {to_rgb(c) for c in charted.values()}


def test_error_maps_share_one_colour_scale_by_default(qtbot, loaded):
    w = loaded
    scene, maps = w.viewports.scene, w.error_maps
    run(qtbot, w, ["tt", "tucker"])
    frame = w.display.frame
    tops = {m: float(e.max()) for m, e in frame.errors.items()}
    assert set(tops) == {"tt", "tucker"} and tops["tt"] != tops["tucker"]
    assert frame.scale.shared
    assert frame.scale.of("tt") == frame.scale.of("tucker") == pytest.approx(max(tops.values()))
    assert "shared scale" in scene.caption(error_slot("tt"))
    info = scene.slots.index(INFO)
    assert [r for _t, r in scene.renderer.colour_bars(info)] == [(0.0, frame.scale.of("tt"))]
    assert len({ax.images[0].norm.vmax for ax in maps._spatial_axes}) == 1
    # per-view scales: recoloured at once, without decoding again
    w.viewports.shared_scale.setChecked(False)
    assert not w.display.frame_task.busy
    assert frame.scale.of("tt") == pytest.approx(tops["tt"])
    assert frame.scale.of("tucker") == pytest.approx(tops["tucker"])
    assert "own scale" in scene.caption(error_slot("tucker"))
    # one bar, in percent of each map's top - the tops are in the captions
    (title, span), = scene.renderer.colour_bars(info)
    assert span == (0.0, 100.0) and "each map's top" in title
    assert f"RMS 0 - {tops['tt']:.3g} (own scale)" in scene.caption(error_slot("tt"))
    assert len({ax.images[0].norm.vmax for ax in maps._spatial_axes}) == 2


def test_angular_maps_report_progress_and_can_be_cancelled(qtbot, loaded, monkeypatch):
    from ttbtf_app import session

    w = loaded
    maps = w.error_maps
    w.tabs.setCurrentWidget(maps)
    run(qtbot, w, ["tt"])
    qtbot.waitUntil(lambda: not w.display.angular_task.busy, timeout=TIMEOUT)  # the run's own
    entered, release, calls = threading.Event(), threading.Event(), []
    real = session.angular_error

    def slow(btf, compressed, texels, progress=None):
        calls.append(len(texels))
        if progress(0.25, "8 of 32 texels") is False:
            raise session.ttcore.Cancelled("stop")
        entered.set()
        release.wait(30)
        return real(btf, compressed, texels, progress=progress)

    monkeypatch.setattr(session, "angular_error", slow)
    maps.average.setChecked(True)
    qtbot.waitUntil(entered.is_set, timeout=TIMEOUT)
    qtbot.waitUntil(lambda: maps.busy_bar.value() == 250, timeout=TIMEOUT)
    assert maps.busy_bar.isVisible() and "8 of 32 texels" in maps.busy_label.text()
    for x in range(5):  # clicks meanwhile do not queue: the newest waits, the rest go
        maps.texel_clicked.emit(x, 1)
    qtbot.mouseClick(maps.busy_cancel, Qt.MouseButton.LeftButton)
    assert not maps.busy_bar.isVisible()
    assert "cancelled" in w.statusBar().currentMessage()
    release.set()
    qtbot.waitUntil(lambda: not w.display.angular_task.busy, timeout=TIMEOUT)
    assert calls == [32]  # the cancelled run stopped; no click was computed after it
    assert "averaged" not in maps.angular_note  # the maps shown are still the older ones


def test_charts_name_each_result_once_and_export_at_300_dpi(qtbot, loaded, tmp_path):
    from PIL import Image

    w = loaded
    run(qtbot, w, ["tt"])
    run(qtbot, w, ["tt"])  # the same settings twice
    w.compression.set_order(list("lxycv"))
    run(qtbot, w, ["tt"])
    ax_r, ax_s = w.charts.ax_ranks, w.charts.ax_speed
    labels = [t.get_text() for t in ax_s.get_legend().get_texts()]
    assert len(labels) == 3 and len(set(labels)) == 3, labels
    assert ax_r.get_legend() is None  # one legend for both charts: a result's one colour
    colours = {tuple(ln.get_color()) if not isinstance(ln.get_color(), str) else ln.get_color()
               for ln in ax_r.get_lines()}
    assert len(colours) == 3  # one colour per result
    # the bonds are named by the orders the results used
    ticks = [t.get_text() for t in ax_r.get_xticklabels()]
    assert "x\u2013y\nl\u2013x" in ticks
    w.charts.export_w.setValue(16.0)
    w.charts.export_h.setValue(6.0)
    w.exports.chart(str(tmp_path / "c.png"))
    w.exports.chart(str(tmp_path / "c.svg"))
    img = Image.open(tmp_path / "c.png")
    assert abs(img.size[0] - 16 / 2.54 * 300) <= 1 and abs(img.size[1] - 6 / 2.54 * 300) <= 1
    assert "TT" in img.info.get("Description", "")
    assert (tmp_path / "c.svg").read_text().count("<svg") == 1
    assert w.errors == []


def test_exports_name_the_result_and_its_settings(qtbot, loaded, tmp_path, monkeypatch):
    import OpenImageIO as oiio

    from ttbtf_app.gui import dialogs

    w = loaded
    run(qtbot, w, ["tt"], eps=0.05)
    asked = []
    monkeypatch.setattr(dialogs, "get_save_path",
                        lambda parent, suggested, caption, flt: asked.append(
                            (suggested, caption)) or str(tmp_path / suggested.split("/")[-1]))
    w.exports.slice()
    suggested, caption = asked[-1]
    v, l = w.view_picker.index(), w.light_picker.index()  # noqa: E741
    assert suggested.endswith(f"-tt-eps0.05-xycvl-v{v}-l{l}.png")
    assert caption.startswith("Export slice: TT (eps 0.05, order xycvl;")
    inp = oiio.ImageInput.open(str(tmp_path / suggested.split("/")[-1]))
    spec = inp.spec()
    inp.close()
    assert "TT (eps 0.05" in spec.getattribute("ImageDescription")
    assert spec.getattribute("ttbtf:method") == "tt"
    job = w.exports.compressed()
    assert asked[-1][0].endswith("-tt-eps0.05-xycvl.ttbtf")
    qtbot.waitUntil(lambda: job.state == DONE, timeout=TIMEOUT)
    assert "TT (eps 0.05" in asked[-1][1]


def test_every_control_keeps_its_size_at_the_minimum_window_size(qtbot, loaded):
    from qtpy.QtWidgets import (
        QAbstractButton,
        QAbstractSlider,
        QAbstractSpinBox,
        QComboBox,
        QLineEdit,
        QWidget,
    )

    from ttbtf_app.gui.window import MIN_SIZE

    w = loaded
    run(qtbot, w, ["tt", "tucker"])
    w.resize(*MIN_SIZE)
    qtbot.waitUntil(lambda: (w.width(), w.height()) == MIN_SIZE, timeout=TIMEOUT)
    kinds = (QAbstractButton, QAbstractSlider, QAbstractSpinBox, QComboBox, QLineEdit)
    squeezed = []
    for c in w.findChildren(QWidget):
        if not isinstance(c, kinds) or not c.isVisibleTo(w) or c.objectName().startswith("qt_"):
            continue
        if type(c).__name__ in ("QToolButton", "QScrollBar", "QDockWidgetTitleButton"):
            continue
        need = c.minimumSizeHint()
        if isinstance(c, QAbstractSlider):
            need.setWidth(60)
        if c.width() < need.width() or c.height() < need.height():
            squeezed.append(f"{type(c).__name__} '{getattr(c, 'text', lambda: '')()}' "
                            f"{c.width()}x{c.height()} < {need.width()}x{need.height()}")
    assert squeezed == []
    assert w.viewports.plotter.width() >= 300 and w.viewports.plotter.height() >= 200
    for canvas in (w.charts.canvas, w.error_maps.canvas):
        assert canvas.minimumHeight() >= 150
    # the charts of these results fit their tab whole: no scrolling either way
    w.tabs.setCurrentWidget(w.charts)
    area = w.charts.area
    qtbot.waitUntil(lambda: w.charts.canvas.size() == area.viewport().size(), timeout=TIMEOUT)
    assert not area.verticalScrollBar().isVisible()
    assert not area.horizontalScrollBar().isVisible()
    # every caption above its picture, none over it
    scene = w.viewports.scene
    scene.render()
    for slot in scene.shown:
        k = scene.slots.index(slot)
        if slot != INFO:
            ren = scene.renderer.plotter.renderers[k]
            top = ren.GetOrigin()[1] + ren.GetSize()[1]
            assert scene.renderer.text_box(k)[2] >= top - 1, slot
    # the results table fits its width: no sideways scrolling
    assert not w.results.table.horizontalScrollBar().isVisible()


def test_switching_meshes_in_scene_mode_shows_no_old_picture(qtbot, loaded, monkeypatch):
    from ttbtf_app import frames

    w = loaded
    vp = w.viewports
    vp.texture_combo.setCurrentIndex(vp.texture_combo.findData(128))
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        vp.set_scene_mode(True)
    held = Held(frames.SceneRenderer.frame)
    monkeypatch.setattr(frames.SceneRenderer, "frame", lambda self, *a, **k: held(self, *a, **k))
    vp.mesh_combo.setCurrentIndex(vp.mesh_combo.findData("sphere"))
    qtbot.waitUntil(held.entered.is_set, timeout=TIMEOUT)
    assert vp.scene.texture_image("original") is None  # not the plane's atlas on a sphere
    assert vp.scene.stale
    # the per-texel maps are the pickers' slice's: a scene frame does not replace them, so
    # they are not marked as being updated (they stayed so for good)
    assert "spatial" not in w.error_maps.stale
    assert "leave scene mode to choose another" in w.error_maps.info.text()
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        held.release.set()
    qtbot.waitUntil(lambda: not w.display.frame_task.busy, timeout=TIMEOUT)
    assert vp.scene.texture_image("original") is not None and not vp.scene.stale
    assert np.asarray(vp.scene.texture_image("original")).shape[:2] == \
        w.display.last_scene_frame.atlas


def test_the_window_shows_the_same_picture_in_slice_and_scene_mode_at_a_sampled_view(
        qtbot, loaded):
    """The plane seen from above (view 0 for the texels near the middle) under a sampled
    light: the scene mode's atlas of the original, rows as the screen shows them, is the
    slice the slice mode shows - x right, y down in both, no mirror image."""
    w = loaded
    vp, lights = w.viewports, w.dataset.lights
    k = next(i for i in range(len(lights.theta)) if round(lights.theta[i]) == 45
             and round(lights.phi[i]) % 90 != 0)  # a light not symmetric about x or y
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        w.light_picker.set_index(k)
    assert w.view_picker.index() == 0 and vp.mesh_key() == "plane"
    slice_rgb = np.asarray(w.display.frame.rgb["original"])
    vp.fill.setValue(0)  # the key light only
    vp.set_light(-float(lights.phi[k]), 90.0 - float(lights.theta[k]))
    vp.texture_combo.setCurrentIndex(vp.texture_combo.findData(128))
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        vp.set_scene_mode(True)
    qtbot.waitUntil(lambda: not w.display.frame_task.busy, timeout=TIMEOUT)
    frame = w.display.last_scene_frame
    atlas = np.asarray(frame.rgb["original"])[::-1]  # atlas rows run up the texture
    size = slice_rgb.shape[0]
    block = atlas.shape[0] // size
    middle = range(size // 2 - 2, size // 2 + 2)  # texels seen within 7 degrees of the normal
    for y in middle:
        for x in middle:
            np.testing.assert_array_equal(atlas[block * y + block // 2, block * x + block // 2],
                                          slice_rgb[y, x], err_msg=f"texel x={x}, y={y}")
