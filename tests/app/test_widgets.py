"""Small pieces of the app: pickers, settings, the results model, the compression panel."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt

from ttcore.btf import bonn81


def test_picker_click_keys_and_mirror(qtbot):
    from ttbtf_app.gui.pickers import DirectionPicker

    d = bonn81()
    p = DirectionPicker("Light", d)
    qtbot.addWidget(p)
    p.resize(200, 220)
    p.show()
    qtbot.waitExposed(p)
    with qtbot.waitSignal(p.changed) as sig:
        qtbot.mouseClick(p, Qt.MouseButton.LeftButton, pos=p.point_of(25).toPoint())
    assert sig.args == [25] and p.index() == 25
    # ring 3 (theta 45) holds indices 19..36: Right/Left walk it and wrap
    p.set_index(36)
    qtbot.keyClick(p, Qt.Key.Key_Right)
    assert p.index() == 19
    qtbot.keyClick(p, Qt.Key.Key_Left)
    assert p.index() == 36
    # Up goes one ring inward at the nearest azimuth, Down outward
    p.set_index(19)  # theta 45, phi 0
    qtbot.keyClick(p, Qt.Key.Key_Up)
    assert d.theta[p.index()] == 30 and d.phi[p.index()] == 0
    qtbot.keyClick(p, Qt.Key.Key_Down)
    qtbot.keyClick(p, Qt.Key.Key_Down)
    assert d.theta[p.index()] == 60
    p.set_index(0)
    qtbot.keyClick(p, Qt.Key.Key_Up)  # nothing inside the centre
    assert p.index() == 0
    p.set_index(8)
    m = p.mirror_index()
    assert d.theta[m] == d.theta[8] and (d.phi[m] - d.phi[8]) % 360 == 180
    assert "theta" in p.toolTip()


def test_settings_reads_are_typed_after_a_fresh_start(tmp_path):
    from ttbtf_app.gui.settings import MAX_RECENT, Settings

    s = Settings(tmp_path / "s.ini")
    s.set("a/flag", False)
    s.set("a/n", 7)
    s.set("a/x", 0.25)
    for i in range(MAX_RECENT + 3):
        s.add_recent(str(tmp_path / f"f{i}.ttbtf"))
    s.sync()
    fresh = Settings(tmp_path / "s.ini")
    assert fresh.get("a/flag", True, bool) is False
    assert fresh.get("a/n", 0, int) == 7
    assert fresh.get("a/x", 0.0, float) == 0.25
    assert fresh.get("missing", "d", str) == "d"
    recent = fresh.recent_files()
    assert len(recent) == MAX_RECENT and recent[0].endswith(f"f{MAX_RECENT + 2}.ttbtf")
    fresh.set("a/json", "{broken")
    assert fresh.get_json("a/json", {"ok": 1}) == {"ok": 1}


def test_compression_panel_specs(qtbot):
    from ttbtf_app.gui.compression import CompressionPanel

    p = CompressionPanel()
    qtbot.addWidget(p)
    p.set_methods(["tt", "tucker"])
    p.eps_field.setValue(0.02)
    assert p.eps_slider.value() > 0
    specs = p.specs()
    assert [s.method for s in specs] == ["tt", "tucker"]
    assert specs[0].eps == pytest.approx(0.02) and specs[0].order is None
    assert specs[0].storage == "float16"
    tucker = p.rank_boxes["tucker"]
    tucker.fixed.setChecked(True)
    tucker.spins[0].setValue(5)
    p.match.setChecked(True)
    p.set_order(list("vlxyc"))
    p.half.setChecked(False)
    tt, tk = p.specs()
    assert tt.order == tuple("vlxyc") and tt.storage == "float32"
    assert tk.order is None  # Tucker does not depend on the order
    assert tk.ranks[0] == 5 and tk.eps is None and tk.matched
    assert "TT(1)/TT(2)" in tk.describe() and tk.describe().startswith("Tucker ranks 5x")
    p.order_box.auto.setChecked(True)
    assert p.specs()[0].order == "auto"
    # the log slider maps back onto the field
    p.eps_slider.setValue(0)
    assert p.eps() == pytest.approx(1e-3)
    st = p.state()
    q = CompressionPanel()
    qtbot.addWidget(q)
    q.restore(st)
    assert q.state() == st


def test_compression_panel_enables_what_the_chosen_methods_take(qtbot):
    from ttbtf_app.gui.compression import CompressionPanel

    p = CompressionPanel()
    qtbot.addWidget(p)
    p.set_methods(["tt"])
    assert not p.rank_boxes["tucker"].isEnabled()  # the Tucker ranks box is off for TT
    assert p.rank_boxes["tt"].isEnabled() and p.order_box.isEnabled()
    p.set_methods(["tucker"])
    assert p.rank_boxes["tucker"].isEnabled() and not p.rank_boxes["tt"].isEnabled()
    assert not p.order_box.isEnabled()  # no chosen method depends on the order
    p.rank_boxes["tucker"].fixed.setChecked(True)
    assert not p.eps_field.isEnabled()  # fixed ranks: the tolerance applies to nothing
    p.set_methods([])
    assert not p.run.isEnabled() and p.specs() == []
    # a TT rank cap is one integer (the registry's Param says so)
    p.set_methods(["tt"])
    p.rank_boxes["tt"].fixed.setChecked(True)
    p.rank_boxes["tt"].spins[0].setValue(7)
    (spec,) = p.specs()
    assert spec.ranks == 7 and spec.eps is None
    # settings of the older single-method combo box still restore ("both": every method)
    p.restore({"method": "both", "eps": 0.03})
    assert p.methods() == list(p.method_checks) and p.eps() == pytest.approx(0.03)
    assert len(p.methods()) >= 2


def test_the_panel_offers_a_method_registered_later(qtbot, monkeypatch):
    """A method the registry gains shows up with its own label, ranks box and job."""
    import dataclasses

    import ttcore
    from ttbtf_app.gui.compression import CompressionPanel

    extra = dataclasses.replace(ttcore.methods.get("tucker"), name="toy3", label="Toy three",
                                short="Toy3", colour="#2ca02c")
    ttcore.methods.register(extra)
    try:
        p = CompressionPanel()
        qtbot.addWidget(p)
        assert p.method_checks["toy3"].text() == "Toy three"
        assert p.rank_boxes["toy3"].title() == "Toy three ranks"
        assert p.rank_boxes["toy3"].match is not None  # a baseline like Tucker: matchable
        p.set_methods(["toy3"])
        assert [s.method for s in p.specs()] == ["toy3"]
        assert p.specs()[0].describe().startswith("Toy3 eps")
    finally:
        ttcore.methods.unregister("toy3")


def test_results_model_sorts_numbers_and_writes_csv(qtbot, tmp_path):
    import csv

    from ttbtf_app.gui.results import ResultsModel, ResultsProxy, write_csv
    from ttbtf_app.session import Result

    class C:
        def __init__(self, method, psnr, nbytes):
            self.method, self.order = method, (0, 1, 2, 3, 4)
            self.settings = {"eps": 0.05}
            self.metrics = {"psnr": psnr, "nbytes": nbytes, "relative_error": 0.1}
            self.decomposition = type("D", (), {"ranks": (1, 2, 1)})()

    m = ResultsModel()
    m.add([Result(C("tt", 9.5, 100)), Result(C("tucker", 30.0, 20)),
           Result(C("tt", 10.5, 5))])
    proxy = ResultsProxy()
    proxy.setSourceModel(m)
    proxy.sort(6, Qt.SortOrder.AscendingOrder)  # PSNR numerically: 9.5 < 10.5 < 30
    assert [proxy.index(i, 6).data() for i in range(3)] == ["9.50", "10.50", "30.00"]
    proxy.setFilterFixedString("tucker")
    assert proxy.rowCount() == 1
    write_csv(tmp_path / "r.csv", m.records())
    rows = list(csv.DictReader(open(tmp_path / "r.csv")))
    assert [r["method"] for r in rows] == ["tt", "tucker", "tt"]
    assert rows[0]["ranks"] == "1x2x1" and float(rows[1]["psnr"]) == 30.0
    assert not list(tmp_path.glob("*.part"))


def test_session_error_maps_and_display(rng):
    from ttbtf_app import session

    ref = rng.random((4, 5, 3)).astype(np.float32) * 255
    approx = ref.copy()
    approx[1, 2] += (3, 4, 0)
    err = session.spatial_error(ref, approx)
    assert err.shape == (4, 5)
    assert err[1, 2] == pytest.approx(np.sqrt(25 / 3)) and err.sum() == pytest.approx(err[1, 2])
    rgb = session.display_rgb(np.full((2, 2, 3), 300.0), "srgb8")
    assert rgb.dtype == np.uint8 and rgb.max() == 255
    lin = session.display_rgb(np.full((2, 2, 3), 0.25), "linear", peak=1.0)
    assert lin[0, 0, 0] == round(255 * 0.25 ** (1 / 2.2))
    t = session.sample_texels((4, 6), 100)
    assert len(t) == 24 and len({tuple(x) for x in t}) == 24


def test_the_order_box_moves_modes_and_explains_the_cost_of_an_order(qtbot):
    from ttbtf_app.gui.compression import OrderBox

    box = OrderBox()
    qtbot.addWidget(box)
    assert box.cost_note.text().startswith("Order x,y,c,v,l (the paper's): ")
    box.list.setCurrentRow(4)  # l
    for _ in range(4):
        qtbot.mouseClick(box.earlier, Qt.MouseButton.LeftButton)
    assert box.order() == tuple("lxycv")
    note = box.cost_note.text()
    assert note.startswith("Order l,x,y,c,v: ") and "size and T_R" in note
    assert "in any order" in note  # frames: the split kernel, no order is slow
    qtbot.mouseClick(box.later, Qt.MouseButton.LeftButton)
    assert box.order() == tuple("xlycv")
    assert box.cost_note.text().startswith("Order x,l,y,c,v: ")
    box.auto.setChecked(True)
    assert not box.earlier.isEnabled() and "Automatic" in box.cost_note.text()


def test_the_picker_draws_azimuths_towards_the_images_y_which_runs_down(qtbot):
    from ttbtf_app.gui.pickers import DirectionPicker

    d = bonn81()
    p = DirectionPicker("Light", d)
    qtbot.addWidget(p)
    p.resize(200, 220)
    centre = p.point_of(0)
    down = int(np.flatnonzero((d.theta == 45) & (d.phi == 80))[0])  # 10 degrees off +y
    right = int(np.flatnonzero((d.theta == 45) & (d.phi == 0))[0])
    assert p.point_of(down).y() > centre.y() + 20  # +y is drawn downwards, as in the slice
    assert p.point_of(right).x() > centre.x() + 20


def test_results_state_how_they_were_made_and_the_view_state_says_why_shown(rng):
    from ttbtf_app.session import NEWEST, SELECTED, Result, ViewState

    class C:
        method, order = "tt", (4, 0, 1, 2, 3)
        settings = {"eps": 0.05}
        metrics = {"psnr": 33.456, "nbytes": 40960.0}
        decomposition = type("D", (), {"ranks": (1, 8, 12, 9, 5, 1)})()

    class F(C):
        settings = {"eps": None, "ranks": [8, 8, 3, 10, 10]}
        method = "tucker"
        order = (0, 1, 2, 3, 4)
        decomposition = type("D", (), {"ranks": (8, 8, 3, 10, 10)})()

    a, b = Result(C()), Result(F())
    assert a.settings_text() == "eps 0.05, order lxycv"
    assert a.summary_text() == "40 KB, 33.5 dB"
    assert a.describe() == "TT (eps 0.05, order lxycv; 40 KB, 33.5 dB)"
    assert a.file_stem() == "tt-eps0.05-lxycv"
    assert b.settings_text() == "ranks 8x8x3x10x10, order-invariant"
    assert b.file_stem() == "tucker-r8x8x3x10x10"

    class P(C):
        method, order = "pca", (0, 1, 2, 3, 4)
        decomposition = type("D", (), {"ranks": (7,), "split": 3, "group_axis": 2})()

    assert Result(P()).settings_text() == "eps 0.05, SVD of (x,y,c) x (v,l), per c"
    assert Result(P()).layout()[0] == "xyc|vl per c"
    assert Result(P()).file_stem() == "pca-eps0.05-xyc-vl-per-c"
    state = ViewState(lambda r: r.method)
    state.clear(["tt", "tucker"])
    state.show([a, b])
    assert state.current is a and state.why == {"tt": NEWEST, "tucker": NEWEST}
    state.show([b], current=b, why=SELECTED)
    assert state.current is b and state.why["tucker"] == SELECTED and state.slots["tt"] is a


def test_angular_error_matches_texel_by_texel_decoding_and_reports_progress():
    import ttcore
    from ttbtf_app import session
    from ttcore import btf as tbtf
    from ttcore import codec

    b = tbtf.default(size=8)
    c = codec.compress(b, method="tucker", eps=0.1)
    texels = session.sample_texels(b.shape, 5)
    X, Y, C, V, L = b.shape
    want = np.zeros((V, L))
    for x, y in texels:
        vv, ll = np.meshgrid(np.arange(V), np.arange(L), indexing="ij")
        q = np.column_stack([np.full(V * L, x), np.full(V * L, y), vv.ravel(), ll.ravel()])
        d = np.asarray(c.texels(q), np.float64).reshape(V, L, C) - b.data[x, y].transpose(1, 2, 0)
        want += (d * d).mean(axis=2)
    seen = []
    got = session.angular_error(b, c, texels, progress=lambda f, m: seen.append(f))
    np.testing.assert_allclose(got, np.sqrt(want / len(texels)), rtol=1e-4, atol=1e-3)
    assert seen == [0.8, 1.0]
    with pytest.raises(ttcore.Cancelled):
        session.angular_error(b, c, texels, progress=lambda f, m: False)


def test_the_picker_takes_any_number_of_directions_such_as_151(qtbot):
    """No 81 assumption: a 151-direction set (UBO2014's count) with slightly jittered rings
    is drawn, clicked and walked like the Bonn 81."""
    from ttbtf_app.gui.pickers import DirectionPicker, rings
    from ttcore.btf import Directions

    rng = np.random.default_rng(3)
    counts = (1, 8, 16, 24, 30, 34, 38)  # 151 in all
    theta, phi = [], []
    for t, n in zip((0, 12, 24, 36, 48, 60, 72), counts, strict=True):
        for k in range(n):
            theta.append(t + (0.3 * rng.standard_normal() if t else 0.0))
            phi.append(360.0 * k / n)
    d = Directions(theta, phi)
    assert len(d) == 151
    assert [len(r) for r in rings(d.theta, d.phi)] == list(counts)
    p = DirectionPicker("View", bonn81())
    qtbot.addWidget(p)
    p.resize(220, 240)
    p.show()
    qtbot.waitExposed(p)
    p.set_directions(d)
    with qtbot.waitSignal(p.changed) as sig:
        qtbot.mouseClick(p, Qt.MouseButton.LeftButton, pos=p.point_of(150).toPoint())
    assert sig.args == [150] and p.index() == 150
    qtbot.keyClick(p, Qt.Key.Key_Right)  # the outer ring (indices 113..150) wraps
    assert p.index() == 113
    qtbot.keyClick(p, Qt.Key.Key_Up)
    assert 79 <= p.index() < 113  # one ring inward (the 34 at theta ~60: 79..112)
    assert abs(d.theta[p.index()] - 60) < 2
    p.set_index(200)
    assert p.index() == 200 % 151


def _overlaps(figure):
    """Pairs of a figure's texts and axes frames that intersect (a text may touch its own
    axes' frame) by more than a pixel each way, and texts that leave the figure."""
    renderer = figure.canvas.get_renderer()
    items = []
    for k, ax in enumerate(figure.axes):
        items.append((k, "frame", ax.get_window_extent(renderer)))
        texts = [ax.title, ax.xaxis.label, ax.yaxis.label]
        for axis in (ax.xaxis, ax.yaxis):  # the tick labels drawn: those inside the limits
            lo, hi = sorted(axis.get_view_interval())
            texts += [t for v, t in zip(axis.get_ticklocs(), axis.get_ticklabels(), strict=True)
                      if lo - 1e-9 <= v <= hi + 1e-9]
        items += [(k, t.get_text(), t.get_window_extent(renderer)) for t in texts
                  if t.get_visible() and t.get_text()]
        if ax.get_legend() is not None:
            items.append((k, "legend", ax.get_legend().get_window_extent(renderer)))
    page = figure.bbox
    out = [(f"{k}:{a}", "outside the figure") for k, a, b in items
           if b.x0 < page.x0 - 1 or b.y0 < page.y0 - 1 or b.x1 > page.x1 + 1
           or b.y1 > page.y1 + 1]
    for i, (ka, a, ba) in enumerate(items):
        for kb, b, bb in items[i + 1:]:
            if ka == kb and "frame" in (a, b):
                continue
            if (min(ba.x1, bb.x1) - max(ba.x0, bb.x0) > 1
                    and min(ba.y1, bb.y1) - max(ba.y0, bb.y0) > 1):
                out.append((f"{ka}:{a}", f"{kb}:{b}"))
    return out


def test_error_map_rows_keep_their_height_and_nothing_in_them_overlaps(qtbot, rng):
    from ttbtf_app.gui.errormaps import ErrorMapsWidget, MapRow

    w = ErrorMapsWidget()
    qtbot.addWidget(w)
    w.resize(700, 260)  # shorter than three rows: the rows keep their height and scroll
    w.show()
    qtbot.waitExposed(w)
    rows = [MapRow(m, f"{m.upper()} (eps 0.05, order xycvl)", spatial=rng.random((32, 32)),
                   angular=rng.random((81, 81))) for m in ("tt", "tucker", "pca")]
    w.set_rows(rows)
    w.set_spatial({r.method: r.spatial for r in rows}, "view 3, light 12")
    w.set_angular({r.method: r.angular for r in rows}, "texel (16, 16)")
    assert w.canvas.height() >= 3 * w.row_height() > w.area.viewport().height()
    assert "view 3, light 12" in w.info.text() and "texel (16, 16)" in w.info.text()
    w.canvas.draw()
    assert len(w.figure.axes) == 12  # 3 rows x (2 maps + 2 colour bars)
    assert _overlaps(w.figure) == []
    # the titles name each row's result once, one line each
    assert all("\n" not in ax.get_title() for ax in w.figure.axes[::2])


def _chart_records(n):
    kinds = (("tt", "xycvl", (1, 8, 12, 9, 5, 1)), ("tucker", "any", (8, 8, 3, 10, 10)),
             ("pca", "xyc|vl", (7,)))
    return [{"id": k, "method": m, "label": m.upper(), "eps": 0.01 * (k + 1), "order": "xycvl",
             "layout": lay, "psnr": 30.0 + k, "nbytes": 4000 * (k + 1), "ranks": ranks,
             "t_random_ms": 0.01, "t_decompose_s": 1.0, "peak_kind": "8-bit (255)"}
            for k, (m, lay, ranks) in ((k, kinds[k % 3]) for k in range(n))]


def test_the_charts_fit_a_small_tab_and_scroll_only_for_a_long_legend(qtbot, tmp_path):
    """The Charts tab at the window's minimum size (about 550 x 230) shows both charts and
    the legend whole - no scrolling, no text over another or cut at the edge; only a
    legend too long for the height makes the tab scroll (down, never sideways)."""
    from ttbtf_app.gui.chartsview import MIN_CANVAS, ChartsWidget

    w = ChartsWidget()
    qtbot.addWidget(w)
    w.resize(550, 230)
    w.show()
    qtbot.waitExposed(w)
    w.set_records(_chart_records(3))
    view = w.area.viewport()
    qtbot.waitUntil(lambda: w.canvas.size() == view.size())
    assert w.canvas.width() >= MIN_CANVAS[0] and w.canvas.height() >= MIN_CANVAS[1]
    assert not w.area.verticalScrollBar().isVisible()
    assert not w.area.horizontalScrollBar().isVisible()
    w.canvas.draw()
    w.grab().save(str(tmp_path / "charts.png"))
    assert _overlaps(w.figure) == []
    ylabel = w.ax_speed.yaxis.label
    # the PSNR label (two lines: it names the peak) no longer than its axis is tall
    renderer = w.figure.canvas.get_renderer()
    assert ylabel.get_window_extent(renderer).height <= w.ax_speed.get_window_extent(
        renderer).height
    w.set_records(_chart_records(14))  # a long session: the legend sets the height
    qtbot.waitUntil(lambda: w.area.verticalScrollBar().isVisible())
    assert not w.area.horizontalScrollBar().isVisible()
    w.canvas.draw()
    assert _overlaps(w.figure) == []


@pytest.mark.parametrize("width", [110, 160, 300])
def test_the_picker_title_fits_its_width_and_always_names_picker_and_direction(qtbot, width):
    from ttbtf_app.gui.pickers import DirectionPicker

    p = DirectionPicker("Light", bonn81())
    qtbot.addWidget(p)
    p.resize(width, width + 20)
    p.show()
    qtbot.waitExposed(p)
    p.set_index(30)
    text = p.title_text()
    assert text.startswith("Light") and "#30" in text
    assert p.fontMetrics().horizontalAdvance(text) <= p.width() - 4
    if width >= 300:
        assert "\u03b8 45\u00b0" in text
