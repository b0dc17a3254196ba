"""The matplotlib chart functions shared by the app and the CLI benchmarks (no Qt)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402

from ttbtf_app import charts  # noqa: E402

RECORDS = [
    {"id": 1, "method": "tt", "label": "TT", "psnr": 30.0, "nbytes": 4000, "t_random_ms": 0.02,
     "t_decompose_s": 1.0, "ranks": (1, 8, 12, 9, 5, 1), "order": "xycvl"},
    {"id": 2, "method": "tt", "label": "TT", "psnr": 25.0, "nbytes": 1000, "t_random_ms": 0.01,
     "t_decompose_s": 0.5, "ranks": (1, 4, 6, 5, 3, 1), "order": "xycvl"},
    {"id": 3, "method": "tucker", "label": "Tucker", "psnr": 28.0, "nbytes": 9000,
     "t_random_ms": 0.2, "t_decompose_s": 2.0, "ranks": (8, 8, 3, 10, 10)},
    {"id": 4, "method": "tucker", "label": "broken", "psnr": None, "nbytes": 10},
]


@pytest.mark.parametrize("x", list(charts.SPEED_AXES))
def test_speed_accuracy_draws_one_sorted_series_per_method(x):
    fig, ax = plt.subplots()
    charts.speed_accuracy(ax, RECORDS, x=x, highlight=[3])
    series = {line.get_label(): line for line in ax.lines if not line.get_label().startswith("_")}
    assert set(series) == {"TT", "N-SVD (Tucker)"}
    tt = series["TT"]
    assert list(tt.get_xdata()) == sorted(r[x] for r in RECORDS[:2])
    assert list(tt.get_ydata()) == [r["psnr"] for r in sorted(RECORDS[:2], key=lambda r: r[x])]
    assert len(series["N-SVD (Tucker)"].get_xdata()) == 1  # the record without PSNR is skipped
    assert len(ax.lines) == 3  # plus the highlight ring of id 3
    assert ax.get_xscale() == "log" and "PSNR" in ax.get_ylabel()
    plt.close(fig)


def test_speed_accuracy_joins_points_in_order_of_size_not_of_time():
    noisy = [dict(RECORDS[0], id=k, nbytes=n, t_random_ms=t, psnr=p)
             for k, (n, t, p) in enumerate([(1000, 0.03, 25.0), (2000, 0.01, 28.0),
                                            (4000, 0.02, 31.0)])]
    fig, ax = plt.subplots()
    charts.speed_accuracy(ax, noisy, x="t_random_ms")
    (tt,) = ax.lines
    assert list(tt.get_xdata()) == [0.03, 0.01, 0.02] and list(tt.get_ydata()) == [25, 28, 31]
    plt.close(fig)


def test_speed_accuracy_rejects_unknown_axis_and_handles_no_data():
    fig, ax = plt.subplots()
    with pytest.raises(ValueError, match="x must be one of"):
        charts.speed_accuracy(ax, RECORDS, x="psnr")
    charts.speed_accuracy(ax, [])
    assert [t.get_text() for t in ax.texts] == ["no results yet"]
    plt.close(fig)


def test_rank_profile_shows_tt_bonds_and_tucker_modes():
    fig, ax = plt.subplots()
    charts.rank_profile(ax, RECORDS)
    lines = [ln for ln in ax.lines]
    assert len(lines) == 2
    np.testing.assert_array_equal(lines[0].get_ydata(), [8, 12, 9, 5])  # inner bonds only
    bars = [p.get_height() for p in ax.patches]
    assert sorted(bars) == sorted([8, 8, 3, 10, 10])
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == list("xycvl")  # the modes of the bars
    bonds = [t.get_text() for t in ax.get_xticklabels(minor=True)]
    assert bonds == ["x\u2013y", "y\u2013c", "c\u2013v", "v\u2013l"]  # the bonds, below
    plt.close(fig)


@pytest.mark.parametrize("width", [4.0, 5.0, 7.0])
def test_rank_profile_tick_labels_never_overlap(width):
    """Modes (bars) and bonds of two orders (lines) on a narrow chart: no tick text
    touches another (the bonds' row sits under the modes')."""
    recs = [*RECORDS[:3], dict(RECORDS[0], id=9, order="lxycv", ranks=(1, 3, 9, 12, 6, 1))]
    fig, ax = plt.subplots(figsize=(width, 2.5), layout="constrained")
    charts.rank_profile(ax, recs)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [(t.get_text(), _bbox(t, renderer)) for minor in (False, True)
             for t in ax.get_xticklabels(minor=minor) if t.get_text() and t.get_visible()]
    assert len(boxes) == 9
    for i, (a, ba) in enumerate(boxes):
        for b, bb in boxes[i + 1:]:
            assert not ba.overlaps(bb), (a, b)
    plt.close(fig)


# ---- sweep figure (ttbtf bench table1)


def _points() -> tuple[list[dict], list[dict]]:
    sweep = [{"method": m, "psnr": 20.0 + k + (3 if m == "tt" else 0), "nbytes": 1000 * (k + 1),
              "t_random_ms": 0.01 * (k + 1) * (5 if m == "tucker" else 1),
              "t_decompose_s": 0.5 * (k + 1), "ranks": [k + 1] * 4}
             for m in ("tt", "tucker") for k in range(4)]
    table = [dict(sweep[5], algorithm="N-SVD"), dict(sweep[1], algorithm="TT (1)"),
             dict(sweep[2], algorithm="TT (2)")]
    return sweep, table


def test_sweep_figure_has_one_panel_per_axis_with_both_methods():
    sweep, table = _points()
    fig = charts.sweep_figure(sweep, table, title="toy")
    axes = fig.get_axes()
    assert [a.get_xlabel() for a in axes] == [charts.SPEED_AXES[k][0] for k in
                                              ("nbytes", "t_random_ms", "t_decompose_s")]
    (legend,) = fig.legends  # the methods once, beside the panels
    assert {t.get_text() for t in legend.get_texts()} == {"TT", "N-SVD (Tucker)"}
    assert "N-SVD" in fig._suptitle.get_text()  # the table rows named from their records
    for ax in axes:
        assert ax.get_legend() is None
        # one curve per method plus the rings of the three table rows (two methods)
        series = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
        assert len(series) == 2
        rings = [ln for ln in ax.get_lines() if ln.get_linestyle() == "None"]
        assert sum(len(ln.get_xdata()) for ln in rings) == 3


def test_table_rows_are_marked_apart_from_the_sweep_lines():
    """A Table-1 row measured in another run (here: a slower T_D) is ringed on its own and
    never joined into the sweep's line, which would draw a trend nobody measured."""
    sweep, table = _points()
    table[0] = dict(table[0], t_decompose_s=40.0)
    fig = charts.sweep_figure(sweep, table)
    ax = fig.get_axes()[2]
    series = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    assert 40.0 not in {float(v) for ln in series for v in ln.get_xdata()}
    rings = [ln for ln in ax.get_lines() if ln.get_linestyle() == "None"]
    assert 40.0 in {float(v) for ln in rings for v in ln.get_xdata()}
    assert ax.get_xlim()[1] >= 40.0                      # the axis reaches the mark
    assert all(ln.get_markeredgecolor() == "black" for ln in rings)


def test_write_sweep_charts_writes_png_and_svg(tmp_path):
    sweep, table = _points()
    paths = charts.write_sweep_charts(tmp_path / "s", sweep, table, title="toy")
    assert [p.suffix for p in paths] == [".png", ".svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in paths[1].read_bytes()[:2000]
    first = paths[1].read_bytes()
    charts.write_sweep_charts(tmp_path / "s", sweep, table, title="toy")
    assert paths[1].read_bytes() == first            # reproducible: no ids or dates change


def test_size_axis_labels_bytes_in_readable_units():
    assert [charts._bytes_label(v) for v in (500, 2e4, 1.5e6, 2e9)] == [
        "500 B", "20 kB", "1.5 MB", "2 GB"]
    wide = [dict(RECORDS[0], id=k, nbytes=n) for k, n in enumerate((3e3, 4e5, 6e6))]
    fig, ax = plt.subplots()
    charts.speed_accuracy(ax, wide, x="nbytes")
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert "10 kB" in labels and "1 MB" in labels and "2 kB" not in labels  # decades only
    plt.close(fig)


def test_the_psnr_axis_states_its_peak():
    assert charts.psnr_label(RECORDS) == "PSNR (dB)"  # records that do not say
    hdr = [dict(r, peak_kind="data maximum") for r in RECORDS]
    assert charts.psnr_label(hdr) == "PSNR (dB; peak: data maximum)"
    mixed = [*hdr[:1], dict(RECORDS[1], peak_kind="8-bit (255)")]
    assert charts.psnr_label(mixed) == "PSNR (dB; peaks differ: 8-bit (255), data maximum)"
    fig, ax = plt.subplots()
    charts.speed_accuracy(ax, hdr)
    assert ax.get_ylabel() == "PSNR (dB; peak: data maximum)"
    charts.speed_accuracy(ax, hdr, label_lines=2)  # a short axis: the peak below
    assert ax.get_ylabel() == "PSNR (dB)\npeak: data maximum"
    plt.close(fig)


# ---- charts fit to publish (issue 20) --------------------------------------------------

def _bbox(artist, renderer):
    return artist.get_window_extent(renderer)


def test_each_result_has_one_colour_and_one_legend_entry_outside_the_data():
    recs = [dict(RECORDS[0], id=1, colour=charts.result_colour(0)),
            dict(RECORDS[0], id=2, colour=charts.result_colour(1)),  # the same settings
            dict(RECORDS[1], id=3, colour=charts.result_colour(2), eps=0.1),
            dict(RECORDS[2], id=4, colour=charts.result_colour(3))]
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(10, 3), layout="constrained")
    charts.rank_profile(ax_r, recs)
    charts.speed_accuracy(ax_s, recs, per_result=True)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in (ax_r, ax_s):
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert len(labels) == 4 and len(set(labels)) == 4, labels
        # the legend lies beside the axes, not over the data
        assert _bbox(ax.get_legend(), renderer).x0 >= _bbox(ax, renderer).x1 - 1
    bond_colours = [ln.get_color() for ln in ax_r.get_lines()]
    assert len(set(bond_colours)) == 3  # three trains, three colours
    assert {p.get_facecolor()[:3] for p in ax_r.patches} == {to_rgb(charts.result_colour(3))}
    names = charts.unique_names(recs)
    assert names[0].endswith("#1") and names[1].endswith("#2") and "#" not in names[2]
    plt.close(fig)


def test_bond_ranks_are_labelled_by_the_order_each_result_used():
    a = dict(RECORDS[0], order="xycvl")
    b = dict(RECORDS[0], id=9, order="lxycv", ranks=(1, 3, 9, 12, 6, 1))
    fig, ax = plt.subplots()
    charts.rank_profile(ax, [a, b])
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == ["x\u2013y\nl\u2013x", "y\u2013c\nx\u2013y", "c\u2013v\ny\u2013c",
                      "v\u2013l\nc\u2013v"]
    assert "xycvl, lxycv" in ax.get_title()
    plt.close(fig)


@pytest.mark.parametrize("width", [3.0, 5.0, 9.0])
def test_log_tick_labels_never_overlap(width):
    spans = [dict(RECORDS[0], id=k, nbytes=n) for k, n in enumerate((2e5, 3.1e5, 7e5, 1.2e6))]
    fig, ax = plt.subplots(figsize=(width, 3))
    charts.speed_accuracy(ax, spans, x="nbytes")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = sorted((_bbox(t, renderer) for t in ax.get_xticklabels()
                    if t.get_text() and t.get_visible()), key=lambda b: b.x0)
    assert len(boxes) >= 2
    for left, right in zip(boxes, boxes[1:], strict=False):
        assert left.x1 < right.x0, [t.get_text() for t in ax.get_xticklabels()]
    plt.close(fig)


def test_log_ticks_are_chosen_for_the_axes_as_laid_out():
    """A small figure whose layout narrows the axes (the legend beside them, as in the
    app's Charts tab): the ticks are picked for the drawn width, at least two, apart."""
    recs = [dict(RECORDS[0], id=k, nbytes=n, label=f"TT result number {k}")
            for k, n in enumerate((3.4e4, 8.1e4, 1.32e5))]
    fig, (_left, ax) = plt.subplots(1, 2, figsize=(5.3, 1.9), dpi=100, layout="constrained")
    charts.speed_accuracy(ax, recs, x="nbytes", per_result=True, label_lines=2)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    lo, hi = ax.get_xlim()
    shown = sorted((_bbox(t, renderer) for v, t in zip(ax.get_xticks(), ax.get_xticklabels(),
                                                       strict=True)
                    if lo <= v <= hi and t.get_text()), key=lambda b: b.x0)
    assert len(shown) >= 2
    for left, right in zip(shown, shown[1:], strict=False):
        assert left.x1 < right.x0
    assert ax.get_ylabel() == "PSNR (dB)"  # these records name no peak: one line
    plt.close(fig)


def test_save_figure_writes_300_dpi_png_and_svg_at_the_chosen_size(tmp_path):
    from PIL import Image

    fig, ax = plt.subplots(figsize=(4, 2))
    charts.speed_accuracy(ax, RECORDS)
    charts.save_figure(fig, tmp_path / "c.png", size=(6.0, 2.5), metadata={"Title": "toy"})
    charts.save_figure(fig, tmp_path / "c.svg", size=(6.0, 2.5))
    img = Image.open(tmp_path / "c.png")
    assert img.size == (1800, 750) and img.info["Title"] == "toy"
    assert img.info["dpi"][0] == pytest.approx(300, abs=1)
    svg = (tmp_path / "c.svg").read_text()
    assert 'width="432pt"' in svg and 'height="180pt"' in svg
    assert tuple(fig.get_size_inches()) == (4.0, 2.0)  # the figure on screen is unchanged
    with pytest.raises(ValueError, match="png or .svg"):
        charts.save_figure(fig, tmp_path / "c.jpg")
    plt.close(fig)
