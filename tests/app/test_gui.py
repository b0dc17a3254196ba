"""The desktop application driven as a user would, under Xvfb (pytest-qt + pytest-xvfb)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SIZE, TIMEOUT, open_default
from qtpy.QtCore import QMimeData, QPointF, Qt, QUrl
from qtpy.QtGui import QDropEvent

from ttbtf_app.frames import error_slot
from ttbtf_app.gui import dialogs
from ttbtf_app.gui.jobs import CANCELLED, DONE
from ttbtf_app.gui.scene import INFO


def run_and_wait(qtbot, w, method: str, rows: int) -> None:
    w.compression.set_methods([method])
    qtbot.mouseClick(w.compression.run, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.results.model.rowCount() == rows, timeout=TIMEOUT)
    qtbot.waitUntil(lambda: not w.controller.jobs.active(), timeout=TIMEOUT)


def background_fraction(img: np.ndarray) -> float:
    return float(np.mean(np.all(img >= 250, axis=2)))


def test_window_shows_default_material_in_3d(qtbot, loaded):
    w = loaded
    assert w.dataset.shape[:2] == (SIZE, SIZE)
    tex = w.viewports.scene.texture_image("original")
    assert tex is not None and tex.shape[:2] == (SIZE, SIZE)
    img = w.viewports.scene.slot_image("original")
    # the textured plane covers a good part of its viewport and is not uniform
    assert background_fraction(img) < 0.9
    assert img.std() > 5
    assert "Shape" in [label for label, _ in w.dataset.facts()]


def test_tt_and_tucker_jobs_add_rows(qtbot, loaded):
    w = loaded
    run_and_wait(qtbot, w, "tt", 1)
    run_and_wait(qtbot, w, "tucker", 2)
    recs = w.results.model.records()
    assert [r["method"] for r in recs] == ["tt", "tucker"]
    assert all(r["psnr"] is not None and r["psnr"] > 10 for r in recs)
    assert [j.state for j in w.controller.jobs.jobs] == [DONE, DONE]
    # both results reach the 3-D view, the charts and the error maps
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        w.compression.set_methods(["tt", "tucker"])  # shown side by side
    qtbot.waitUntil(lambda: w.viewports.scene.texture_image("tucker") is not None, timeout=TIMEOUT)
    assert w.viewports.scene.texture_image("tt") is not None
    assert w.viewports.scene.texture_image(error_slot("tucker")) is not None
    assert w.viewports.scene.texture_image(error_slot("tt")) is not None
    assert len(w.charts.ax_speed.lines) >= 2
    # selecting a row drives the views: the error map follows the selected result
    assert w.display.current.method == "tucker"
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        w.results.table.selectRow(0)
    assert w.display.current.method == "tt"
    assert [r.method for r in w.error_maps.rows if r.spatial is not None] == ["tt", "tucker"]
    # sorting by PSNR through the proxy keeps rows intact
    w.results.table.sortByColumn(6, Qt.SortOrder.DescendingOrder)
    top = w.results.proxy.mapToSource(w.results.proxy.index(0, 0)).row()
    assert recs[top]["psnr"] == max(r["psnr"] for r in recs)


def test_changing_the_light_changes_the_texture(qtbot, loaded):
    w = loaded
    before_tex = w.viewports.scene.texture_image("original").copy()
    before = w.viewports.scene.slot_image("original")
    picker = w.light_picker
    target = 60  # a grazing light on the outer ring
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        qtbot.mouseClick(picker, Qt.MouseButton.LeftButton,
                         pos=picker.point_of(target).toPoint())
    assert picker.index() == target
    after_tex = w.viewports.scene.texture_image("original")
    after = w.viewports.scene.slot_image("original")
    assert not np.array_equal(before_tex, after_tex)
    assert np.abs(after.astype(int) - before.astype(int)).mean() > 1  # pixels differ
    assert after.std() > 2 and background_fraction(after) < 0.9  # not blank
    # the keyboard steps too: Right moves along the ring
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        qtbot.keyClick(picker, Qt.Key.Key_Right)
    assert picker.index() == target + 1


def test_cancel_a_running_job_leaves_no_row(qtbot, loaded, gate):
    w = loaded
    w.compression.set_methods(["tt"])
    qtbot.mouseClick(w.compression.run, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(gate.entered.is_set, timeout=TIMEOUT)
    job = w.controller.jobs.jobs[0]
    row = next(r for r in w.jobs_panel.rows if r.job is job)
    assert row.cancel.isEnabled()
    qtbot.mouseClick(row.cancel, Qt.MouseButton.LeftButton)
    gate.release.set()
    qtbot.waitUntil(lambda: job.state == CANCELLED, timeout=TIMEOUT)
    assert w.results.model.rowCount() == 0
    assert "cancelled" in row.status.text()
    assert not row.cancel.isEnabled()
    assert w.errors == []


def test_cancel_an_export_leaves_no_file(qtbot, loaded, gate, tmp_path, monkeypatch):
    w = loaded
    gate.armed = False
    run_and_wait(qtbot, w, "tt", 1)
    out = tmp_path / "out" / "cancelled.ttbtf"
    out.parent.mkdir()
    monkeypatch.setattr(dialogs, "get_save_path", lambda *a: str(out))
    gate.armed = True
    save = w.exports.compressed()
    qtbot.waitUntil(gate.entered.is_set, timeout=TIMEOUT)
    w.controller.jobs.cancel(save)
    gate.release.set()
    qtbot.waitUntil(lambda: save.state == CANCELLED, timeout=TIMEOUT)
    assert list(out.parent.iterdir()) == []  # neither the file nor a temporary one


def test_export_and_reopen_a_compressed_file(qtbot, loaded, tmp_path, monkeypatch):
    w = loaded
    run_and_wait(qtbot, w, "tt", 1)
    path = tmp_path / "tt.ttbtf"
    monkeypatch.setattr(dialogs, "get_save_path", lambda *a: str(path))
    job = w.exports.compressed()
    qtbot.waitUntil(lambda: job.state == DONE, timeout=TIMEOUT)
    assert path.is_file()
    original = w.results.model.records()[0]

    # drop the file on the window: it joins the session next to the original
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(path))])
    event = QDropEvent(QPointF(20, 20), Qt.DropAction.CopyAction, mime,
                       Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier)
    with qtbot.waitSignal(w.dataset_changed, timeout=TIMEOUT):
        w.dropEvent(event)
    recs = w.results.model.records()
    assert len(recs) == 2 and recs[1]["source"] == str(path)
    assert recs[1]["method"] == original["method"]
    assert recs[1]["psnr"] == pytest.approx(original["psnr"], rel=1e-6)
    assert str(path) in w.settings.recent_files()
    # the reopened result decodes the same slice
    a = w.results.model.result(0).compressed.image(3, 5)
    b = w.results.model.result(1).compressed.image(3, 5)
    np.testing.assert_allclose(a, b, rtol=1e-3, atol=0.5)


def test_open_a_corrupt_file_shows_the_error(qtbot, loaded, tmp_path):
    w = loaded
    bad = tmp_path / "broken.ttbtf"
    bad.write_bytes(b"this is not a compressed BTF" * 10)
    before = w.dataset
    with qtbot.waitSignal(w.error_shown, timeout=TIMEOUT):
        w.open_path(str(bad))
    assert len(w.errors) == 1
    title, message = w.errors[0]
    assert title == "Cannot open file"
    assert str(bad) in message and len(message) > len(str(bad)) + 5
    assert w.dataset is before  # nothing half-opened
    assert "Cannot open file" in w.statusBar().currentMessage()


def test_open_a_ubo2003_zip_from_the_file_menu(qtbot, window, tmp_path, monkeypatch):
    from ttcore import btf as tbtf

    src = tbtf.default(size=8)
    path = tbtf.save_ubo2003(src, tmp_path / "UBO_TEST.zip", format="png")
    monkeypatch.setattr(dialogs, "get_open_path", lambda *a, **k: str(path))
    action = next(a for a in window.menuBar().actions()[0].menu().actions()
                  if a.text() == "&Open...")
    with qtbot.waitSignals([window.dataset_changed, window.frame_shown], timeout=TIMEOUT):
        action.trigger()
    assert window.dataset.shape == src.shape
    np.testing.assert_array_equal(window.dataset.btf.data, src.data)
    assert window.settings.recent_files() == [str(path)]
    assert window.settings.last_folder() == str(tmp_path)
    assert window.errors == []
    # a damaged zip is refused with the reader's message, and the dataset stays
    bad = tmp_path / "UBO_BAD.zip"
    bad.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
    with qtbot.waitSignal(window.error_shown, timeout=TIMEOUT):
        window.open_path(bad)
    assert window.errors and str(bad) in window.errors[0][1]
    assert window.dataset.shape == src.shape


def test_close_with_a_job_running_asks_cancels_and_waits(qtbot, loaded, gate, monkeypatch):
    w = loaded
    asked = []
    monkeypatch.setattr(dialogs, "ask_yes_no", lambda *a: asked.append(a) or False)
    w.compression.set_methods(["tt", "tucker"])
    w.run_jobs()
    qtbot.waitUntil(gate.entered.is_set, timeout=TIMEOUT)
    assert len(w.controller.jobs.active()) == 2
    w.close()  # answered No: the window stays
    assert len(asked) == 1 and w.isVisible()

    def yes(*a):
        asked.append(a)
        gate.release.set()  # the worker may go on once the user has answered
        return True

    monkeypatch.setattr(dialogs, "ask_yes_no", yes)
    w.close()
    assert len(asked) == 2 and not w.isVisible()
    jobs = w.controller.jobs.jobs
    assert all(j.cancel_requested for j in jobs)
    qtbot.waitUntil(lambda: all(j.state == CANCELLED for j in jobs), timeout=TIMEOUT)
    assert w.results.model.rowCount() == 0


def test_settings_are_remembered(qtbot, make_window, settings):
    w = make_window()
    w.compression.set_methods(["tucker"])
    w.compression.set_eps(0.02)
    w.viewports.mesh_combo.setCurrentIndex(w.viewports.mesh_combo.findData("sphere"))
    w.light_picker.set_index(12)
    w.close()
    w2 = make_window(settings)
    assert w2.compression.methods() == ["tucker"]
    assert w2.compression.eps() == pytest.approx(0.02)
    assert w2.viewports.mesh_combo.currentData() == "sphere"
    assert w2.viewports.scene.mesh_name == "sphere"
    assert w2.light_picker.index() == 12


def test_error_maps_follow_the_clicked_texel(qtbot, loaded):
    w = loaded
    with qtbot.waitSignal(w.angular_shown, timeout=TIMEOUT):
        run_and_wait(qtbot, w, "tt", 1)
    (row,) = w.error_maps.rows
    assert row.angular.shape == (81, 81)
    assert "texel" in w.error_maps.angular_note
    with qtbot.waitSignal(w.angular_shown, timeout=TIMEOUT):
        w.error_maps.texel_clicked.emit(2, 3)
    with qtbot.waitSignal(w.angular_shown, timeout=TIMEOUT):
        w.error_maps.average.setChecked(True)
    assert "averaged over" in w.error_maps.angular_note
    assert all(ax.images for ax in w.error_maps.figure.axes if ax.get_label() != "<colorbar>")
    assert sum(ax.get_label() == "<colorbar>" for ax in w.error_maps.figure.axes) == 2


def test_exports_slice_chart_screenshot_and_csv(qtbot, loaded, tmp_path):
    import OpenImageIO as oiio

    w = loaded
    run_and_wait(qtbot, w, "tt", 1)
    for name in ("slice.png", "slice.exr"):
        w.exports.slice(str(tmp_path / name))
        inp = oiio.ImageInput.open(str(tmp_path / name))
        spec = inp.spec()
        inp.close()
        assert (spec.width, spec.height, spec.nchannels) == (SIZE, SIZE, 3)
    w.exports.chart(str(tmp_path / "charts.svg"))
    assert (tmp_path / "charts.svg").read_text().lstrip().startswith("<?xml")
    w.exports.screenshot(str(tmp_path / "view.png"))
    assert (tmp_path / "view.png").stat().st_size > 1000
    w.exports.csv(str(tmp_path / "results.csv"))
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert lines[0].startswith("label,method") and len(lines) == 2
    assert w.errors == []


def test_screenshot_hook(tmp_path):
    out = tmp_path / "shot.png"
    proc = subprocess.run([sys.executable, "-m", "ttbtf_app.gui", "--screenshot", str(out),
                           "--compress", "tt", "--size", "8", "--settings",
                           str(tmp_path / "s.ini")],
                          capture_output=True, text=True, timeout=180,
                          cwd=Path(__file__).parents[2])
    assert proc.returncode == 0, proc.stderr[-2000:]
    from qtpy.QtGui import QImage

    img = QImage(str(out))
    assert img.width() > 800 and img.height() > 500


def test_every_control_has_a_tooltip_and_main_actions_have_shortcuts(window):
    from qtpy.QtWidgets import (
        QAbstractButton,
        QAbstractSlider,
        QAbstractSpinBox,
        QComboBox,
        QLineEdit,
        QListWidget,
        QTableView,
    )

    kinds = (QAbstractButton, QAbstractSlider, QAbstractSpinBox, QComboBox, QLineEdit,
             QListWidget, QTableView)
    from qtpy.QtWidgets import QWidget

    controls = [c for c in window.findChildren(QWidget) if isinstance(c, kinds)]
    assert len(controls) > 20
    missing = [f"{type(c).__name__} {c.objectName()} {type(c.parent()).__name__}" for c in controls
               if not c.toolTip() and c.isVisibleTo(window)
               and type(c).__name__ not in ("QToolButton", "QDockWidgetTitleButton", "QScrollBar")
               and not c.objectName().startswith("qt_")  # Qt's own dock buttons
               and not isinstance(c.parent(), kinds)]  # parts of a composite control
    assert missing == [], missing
    from qtpy.QtGui import QAction

    shortcuts = {a.text(): a.shortcut().toString() for a in window.findChildren(QAction)}
    for name in ("&Open...", "&Run", "Export &compressed file...", "&Quit"):
        assert shortcuts[name], name


def test_a_failing_job_shows_its_message_in_the_window(qtbot, loaded, monkeypatch):
    w = loaded

    def broken(btf, spec, progress):
        progress(0.1, "starting")
        raise ValueError("eps must lie in [0, 1), got 7 (choose a smaller tolerance)")

    monkeypatch.setattr("ttbtf_app.session.run_job", broken)
    w.compression.set_methods(["tt", "tucker"])
    jobs = w.run_jobs()
    qtbot.waitUntil(lambda: not w.controller.jobs.active(), timeout=TIMEOUT)
    assert [j.state for j in jobs] == ["failed", "failed"]  # the queue went on after a failure
    row = next(r for r in w.jobs_panel.rows if r.job is jobs[0])
    assert "eps must lie in [0, 1)" in row.status.text()
    assert "eps must lie" in w.statusBar().currentMessage()
    assert w.results.model.rowCount() == 0 and w.isVisible()


def test_tucker_with_the_matched_pairs_of_every_matching_method(qtbot, window):
    """One check box: the Tucker, then (1) same PSNR and (2) same size of every method the
    registry can match to it (TT(1), TT(2), and so on for later methods)."""
    from ttbtf_app import session

    w = window
    w.dataset_panel.size_spin.setValue(8)  # matching bisects over TT roundings: keep it tiny
    open_default(qtbot, w)
    w.compression.set_methods(["tucker"])
    w.compression.match.setChecked(True)
    others = session.matchers("tucker")
    assert "tt" in [m.name for m in others]
    run_and_wait(qtbot, w, "tucker", 1 + 2 * len(others))
    recs = w.results.model.records()
    assert [r["label"] for r in recs] == ["Tucker"] + [f"{m.short}({k})" for m in others
                                                       for k in (1, 2)]
    assert [r["method"] for r in recs] == ["tucker"] + [m.name for m in others for _ in "12"]


def test_inspect_a_compressed_file_without_its_source(qtbot, make_window, tmp_path,
                                                      monkeypatch):
    w = make_window()
    open_default(qtbot, w)
    run_and_wait(qtbot, w, "tt", 1)
    path = tmp_path / "alone.ttbtf"
    job = w.exports.compressed(str(path))
    qtbot.waitUntil(lambda: job.state == DONE, timeout=TIMEOUT)
    w.close()

    w2 = make_window()
    with qtbot.waitSignals([w2.dataset_changed, w2.frame_shown], timeout=TIMEOUT):
        w2.open_path(path)
    assert w2.dataset.btf is None and w2.dataset.shape[:2] == (SIZE, SIZE)
    assert w2.results.model.rowCount() == 1
    scene = w2.viewports.scene
    qtbot.waitUntil(lambda: scene.texture_image("tt") is not None, timeout=TIMEOUT)
    assert scene.texture_image("original") is None  # no original to show or compare with
    assert "Storage" in dict(w2.dataset.facts())
    assert w2.run_jobs() == [] and "Nothing to compress" in w2.errors[-1][0]


def test_a_result_for_a_dataset_no_longer_open_is_dropped(qtbot, loaded, gate):
    w = loaded
    w.compression.set_methods(["tt"])
    job = w.run_jobs()[0]
    qtbot.waitUntil(gate.entered.is_set, timeout=TIMEOUT)
    open_default(qtbot, w)  # a new dataset while the job runs
    gate.release.set()
    qtbot.waitUntil(lambda: job.state == DONE, timeout=TIMEOUT)
    assert w.results.model.rowCount() == 0
    assert "no longer open" in w.statusBar().currentMessage()


def test_library_meshes_and_layouts(qtbot, window):
    w = window
    lib = [a for a in w.menus.library.actions()]
    assert len(lib) >= 2
    with qtbot.waitSignals([w.dataset_changed, w.frame_shown], timeout=TIMEOUT):
        lib[1].trigger()
    assert w.dataset.name == lib[1].text()
    for k in range(w.viewports.mesh_combo.count()):
        w.viewports.mesh_combo.setCurrentIndex(k)
        img = w.viewports.scene.slot_image("original")
        assert img.std() > 2 and background_fraction(img) < 0.95, k
    with qtbot.waitActive(w):  # shortcuts reach the active window only
        w.activateWindow()
    w.results.table.setFocus()
    qtbot.keyClick(w.results.table, Qt.Key.Key_2, Qt.KeyboardModifier.ControlModifier)
    assert w.viewports.scene.layout == "original"
    full = w.viewports.scene.image()
    assert background_fraction(full) < 0.9
    qtbot.keyClick(w.results.table, Qt.Key.Key_1, Qt.KeyboardModifier.ControlModifier)
    assert w.viewports.scene.layout == "compare"
    qtbot.mouseClick(w.viewports.reset_camera, Qt.MouseButton.LeftButton)
    assert w.viewports.scene.slot_image("original").std() > 2


def test_warnings_of_a_job_are_shown_with_it(qtbot, loaded, monkeypatch):
    import warnings

    from ttbtf_app import session

    w = loaded
    real = session.run_job

    def warns(btf, spec, progress):
        warnings.warn("the rank cap binds: error above eps", UserWarning, stacklevel=1)
        return real(btf, spec, progress)

    monkeypatch.setattr(session, "run_job", warns)
    run_and_wait(qtbot, w, "tt", 1)
    job = w.controller.jobs.jobs[0]
    assert job.warnings == ["UserWarning: the rank cap binds: error above eps"]
    row = next(r for r in w.jobs_panel.rows if r.job is job)
    assert "rank cap binds" in row.status.text()
    assert "rank cap binds" in w.statusBar().currentMessage()


def test_nan_and_noise_btfs_give_clear_messages_and_write_nothing(qtbot, window, tmp_path):
    """Stability (issue 10): a NaN-holding BTF fails its job with the reason; noise warns."""
    from ttcore.btf import BTF, Directions, bonn81, save_imagestack, save_ubo2003

    d = Directions([0, 30, 60], [0, 90, 180])
    data = np.random.default_rng(0).random((6, 5, 3, 3, 3)).astype(np.float32)
    data[1, 2, 0, 1, 1] = np.nan
    stack = save_imagestack(BTF(data, d, d, encoding="linear", name="nan"), tmp_path / "nan",
                            format="exr")
    with qtbot.waitSignal(window.dataset_changed, timeout=TIMEOUT):
        window.open_path(str(stack))
    window.compression.set_methods(["tt"])
    jobs = window.run_jobs()
    qtbot.waitUntil(lambda: not window.controller.jobs.active(), timeout=TIMEOUT)
    assert [j.state for j in jobs] == ["failed"]
    row = next(r for r in window.jobs_panel.rows if r.job is jobs[0])
    assert "NaN or Inf" in row.status.text() and "x=1, y=2" in row.status.text()
    assert window.results.model.rowCount() == 0

    rng = np.random.default_rng(1)
    noise = BTF(rng.integers(0, 256, (6, 6, 3, 81, 81), dtype=np.uint8), bonn81(), bonn81(),
                name="noise")
    src = save_ubo2003(noise, tmp_path / "noise.zip", format="png")
    before = set(tmp_path.rglob("*"))
    with qtbot.waitSignal(window.dataset_changed, timeout=TIMEOUT):
        window.open_path(str(src))
    run_and_wait(qtbot, window, "tt", 1)
    job = window.controller.jobs.jobs[-1]
    assert any("does not compress" in w for w in job.warnings), job.warnings
    row = next(r for r in window.jobs_panel.rows if r.job is job)
    assert "does not compress" in row.status.text()
    assert set(tmp_path.rglob("*")) == before  # compressing writes no file by itself


# ---- scene mode (issue 9) ------------------------------------------------------------------

def _scene_on(qtbot, w) -> dict:
    combo = w.viewports.texture_combo
    combo.setCurrentIndex(combo.findData(128))  # small atlases: quick
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        qtbot.mouseClick(w.viewports.scene_check, Qt.MouseButton.LeftButton)
    assert w.viewports.scene.scene_mode and w.viewports.scene_check.isChecked()
    return w.display.last_scene_frame


def test_scene_mode_renders_per_texel_in_a_worker_and_follows_light_and_camera(
        qtbot, loaded, monkeypatch, tmp_path):
    import threading

    from ttbtf_app import frames

    w = loaded
    threads = []
    real = frames.SceneRenderer.frame

    def spy(self, *a, **k):
        threads.append(threading.current_thread())
        return real(self, *a, **k)

    monkeypatch.setattr(frames.SceneRenderer, "frame", spy)
    w.viewports.mesh_combo.setCurrentIndex(w.viewports.mesh_combo.findData("sphere"))
    frame = _scene_on(qtbot, w)
    assert threads and all(t is not threading.main_thread() for t in threads)
    tex = w.viewports.scene.texture_image("original")
    assert tex.shape[:2] == frame.atlas  # the atlas, not a slice
    st = frame.stats["original"]
    assert 0 < st["decodes"] < 2 * frame.atlas[0] * frame.atlas[1]  # the visible part, twice
    # each viewport its decoding time, the info cell the count they share
    assert "decoded in" in w.viewports.scene.caption("original")
    assert f"{st['decodes']:,} texel decodes in every viewport" in w.viewports.scene.caption(
        INFO)
    assert w.viewports.scene.slot_image("original").std() > 2
    # the light moves: Alt+Right turns it 15 degrees and a new frame shows
    az = w.viewports.light()[0]
    with qtbot.waitActive(w):
        w.activateWindow()
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        qtbot.keyClick(w.results.table, Qt.Key.Key_Right, Qt.KeyboardModifier.AltModifier)
    assert w.viewports.light()[0] == (az + 15) % 360
    assert not np.array_equal(w.viewports.scene.texture_image("original"), tex)
    # the camera orbits: a new frame shows other texels
    visible = frame.stats["plan"]["texels_visible"]
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        w.viewports.plotter.camera.Azimuth(90)
    assert w.display.last_scene_frame is not frame
    assert w.display.last_scene_frame.stats["plan"]["texels_visible"] != visible or not \
        np.array_equal(w.viewports.scene.texture_image("original"), tex)
    # interpolated mode asks for more (texel, view, light) triples than nearest
    n_near = w.display.last_scene_frame.stats["original"]["decodes"]
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        w.viewports.scene_mode_combo.setCurrentIndex(w.viewports.scene_mode_combo.findData("interpolated"))
    assert w.display.last_scene_frame.stats["original"]["decodes"] > n_near
    # a user's mesh file: refused without texture coordinates, rendered with them
    import pyvista as pv

    mesh = pv.Sphere(theta_resolution=24, phi_resolution=12).texture_map_to_sphere(
        prevent_seam=False)
    good, bare = tmp_path / "ball.vtp", tmp_path / "bare.vtp"
    mesh.save(good)
    pv.Sphere().save(bare)
    monkeypatch.setattr(dialogs, "get_open_path", lambda *a, **k: str(bare))
    assert not w.viewports.load_mesh()
    assert "no texture coordinates" in w.errors[-1][1]
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        assert w.viewports.load_mesh(str(good))
    assert w.viewports.mesh_combo.currentText() == "ball.vtp"
    assert w.display.last_scene_frame.stats["original"]["decodes"] > 0
    assert w.viewports.scene.slot_image("original").std() > 2
    # back to slices: the pickers drive the view again
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        qtbot.mouseClick(w.viewports.scene_check, Qt.MouseButton.LeftButton)
    assert not w.viewports.scene.scene_mode and w.light_picker.isEnabled()
    assert w.viewports.scene.texture_image("original").shape[:2] == (SIZE, SIZE)


def test_newer_scene_requests_supersede_a_frame_in_flight(qtbot, loaded, monkeypatch):
    import threading

    from ttbtf_app import frames

    w = loaded
    _scene_on(qtbot, w)
    entered, release = threading.Event(), threading.Event()
    lights = []
    real = frames.SceneRenderer.frame

    def slow(self, mesh, key, sources, camera, light, *a, **k):
        lights.append(light.direction)
        if len(lights) == 1:
            entered.set()
            release.wait(30)
        return real(self, mesh, key, sources, camera, light, *a, **k)

    monkeypatch.setattr(frames.SceneRenderer, "frame", slow)
    dropped = w.display.frame_task.dropped_count
    w.viewports.set_light(10, 20)
    w.display.request_scene_frame()
    qtbot.waitUntil(entered.is_set, timeout=TIMEOUT)
    for az in range(20, 200, 20):  # the user keeps dragging the light
        w.viewports.set_light(az, 30)
        w.display.request_scene_frame()
    with qtbot.waitSignal(w.frame_shown, timeout=TIMEOUT):
        release.set()
    qtbot.waitUntil(lambda: not w.display.frame_task.busy, timeout=TIMEOUT)
    # the frame in flight was dropped; of the ten requests made meanwhile only the last ran
    assert w.display.frame_task.dropped_count >= dropped + 1
    assert len(lights) == 2
    from ttcore.render import Light

    assert np.allclose(lights[-1], Light.from_angles(180, 30).direction)


def test_the_viewports_follow_the_chosen_methods(qtbot, window):
    import ttcore

    w = window
    vp = w.viewports
    names = list(ttcore.methods.names())
    w.compression.set_methods(names)
    assert vp.scene.shown == ("original", *names, "info", *(error_slot(n) for n in names))
    w.compression.set_methods(names[:1])
    assert vp.scene.shown == ("original", names[0], "info", error_slot(names[0]))
    assert [vp.layout_combo.itemData(k) for k in range(vp.layout_combo.count())] == [
        "compare", "original", names[0], error_slot(names[0])]
    layouts = [a.text() for a in w.menus.view.actions() if a.shortcut().toString()
               .startswith("Ctrl+") and a.shortcut().toString()[5:].isdigit()]
    assert layouts == [vp.layout_combo.itemText(k) for k in range(vp.layout_combo.count())]
    assert not w.compression.rank_boxes[names[1]].isEnabled()
