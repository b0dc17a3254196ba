import math

import numpy as np
import pytest

from ttcore import Cancelled
from ttcore._validate import (
    InsufficientMemoryError,
    check_array,
    check_eps,
    check_indices,
    check_memory,
    check_order,
)
from ttcore.metrics import psnr, psnr_from_relative_error, relative_error
from ttcore.progress import eta_text, report, scaled, with_eta


def test_report_cancels_on_false():
    seen = []
    report(lambda f, m: seen.append((f, m)), 0.5, "half")
    assert seen == [(0.5, "half")]
    with pytest.raises(Cancelled, match="50%"):
        report(lambda f, m: False, 0.5, "half")


def test_scaled_maps_fraction():
    seen = []
    sub = scaled(lambda f, m: seen.append(f), 0.2, 0.6)
    sub(0.5, "x")
    assert seen == [pytest.approx(0.4)]
    assert scaled(None, 0, 1) is None


@pytest.mark.parametrize("bad", [np.zeros(()), np.zeros((0, 3)), np.array([1.0, np.nan]),
                                 np.array([np.inf]), np.array(["a"])])
def test_check_array_rejects(bad):
    with pytest.raises(ValueError):
        check_array(bad)


@pytest.mark.parametrize("eps", [-0.1, 1.0, float("nan"), "x"])
def test_check_eps_rejects(eps):
    with pytest.raises(ValueError, match="eps"):
        check_eps(eps)


def test_check_order():
    assert check_order(None, 3) == (0, 1, 2)
    assert check_order([2, 0, 1], 3) == (2, 0, 1)
    with pytest.raises(ValueError, match="permutation"):
        check_order([0, 0, 1], 3)


def test_check_indices():
    idx = check_indices([[0, 1], [2, 3]], (3, 4))
    assert idx.shape == (2, 2)
    with pytest.raises(IndexError, match="index 4 out of range for axis 1"):
        check_indices([[0, 4]], (3, 4))
    with pytest.raises(IndexError, match="index -1"):
        check_indices([[-1, 0]], (3, 4))
    with pytest.raises(ValueError, match=r"shape \(M, 2\)"):
        check_indices([[0, 1, 2]], (3, 4))


def test_check_indices_one_unsigned_bound_per_column():
    """Each column is checked by its largest value seen as unsigned: the last legal index
    passes, one past it and every negative (down to the most negative intp) fail, in any
    row and in a non-contiguous array, and the first offender (row-major) is named."""
    lo = np.iinfo(np.intp).min
    ok = np.array([[2, 3], [0, 0]] * 50)
    assert check_indices(ok, (3, 4)) is not None
    for bad_value, message in ((3, "index 3 out of range for axis 0"), (-1, "index -1"),
                               (lo, f"index {lo}")):
        arr = ok.copy()
        arr[77, 0] = bad_value
        with pytest.raises(IndexError, match=message + r".*\(row 77 of the query\)"):
            check_indices(arr, (3, 4))
    arr = ok.copy()
    arr[90, 1], arr[40, 0] = -5, 9   # the first in row-major order is named
    with pytest.raises(IndexError, match=r"index 9 out of range for axis 0 .*row 40"):
        check_indices(arr, (3, 4))
    wide = np.zeros((4, 6), np.intp)
    wide[:, ::2] = [[0, 1, 2]] * 4
    wide[3, 2] = -2
    with pytest.raises(IndexError, match="index -2"):   # a strided (non-contiguous) view
        check_indices(wide[:, ::2], (3, 3, 3))
    assert check_indices(wide[:3, ::2], (3, 3, 3)).shape == (3, 3)


def test_check_memory(monkeypatch):
    monkeypatch.setenv("TTBTF_MAX_BYTES", "1000")
    check_memory(10, "small")
    with pytest.raises(InsufficientMemoryError, match="big job"):
        check_memory(10**6, "big job")
    monkeypatch.setenv("TTBTF_MAX_BYTES", "lots")
    with pytest.raises(ValueError, match="TTBTF_MAX_BYTES"):
        check_memory(10, "small")


def test_the_memory_probe_asks_the_os_through_psutil(monkeypatch):
    """Not /proc/meminfo (Linux only): psutil asks each OS its own way."""
    import psutil

    from ttcore import _validate

    monkeypatch.delenv("TTBTF_MAX_BYTES", raising=False)
    monkeypatch.setattr(psutil, "virtual_memory",
                        lambda: type("VM", (), {"available": 5000})())
    assert _validate.available_memory() == 5000
    with pytest.raises(InsufficientMemoryError, match="only 4.39 kiB may be used"):
        check_memory(4501, "a job")             # 90 % of what the OS reports


def test_an_unknown_memory_size_is_said_not_guessed(monkeypatch, caplog):
    import psutil

    from ttcore import _validate

    def broken():
        raise NotImplementedError("no memory probe here")

    monkeypatch.setattr(psutil, "virtual_memory", broken)
    monkeypatch.setattr(_validate, "_warned_unknown", False)
    monkeypatch.delenv("TTBTF_MAX_BYTES", raising=False)
    assert _validate.available_memory() is None
    with caplog.at_level("WARNING", logger="ttcore._validate"):
        check_memory(10**15, "a huge job")      # cannot know: not refused, but said
        check_memory(10**15, "another")
    assert caplog.text.count("cannot tell how much memory") == 1
    monkeypatch.setenv("TTBTF_MAX_BYTES", "1000")
    with pytest.raises(InsufficientMemoryError):
        check_memory(10**6, "capped by the variable")


def test_a_streamed_budget_is_not_guessed_either(monkeypatch):
    """The scale layer's default budget (half the available memory) when the OS cannot say:
    a clear refusal (it was ``None * 0.5``, a TypeError), or the variable's cap."""
    import psutil

    from ttcore.scale import default_budget

    def broken():
        raise NotImplementedError("no memory probe here")

    monkeypatch.setattr(psutil, "virtual_memory", broken)
    monkeypatch.delenv("TTBTF_MAX_BYTES", raising=False)
    with pytest.raises(ValueError, match="--memory SIZE"):
        default_budget()
    monkeypatch.setenv("TTBTF_MAX_BYTES", "4096")
    assert default_budget() == 4096


def test_metrics(rng):
    a = rng.random((10, 10)) * 255
    b = a + 1.0
    assert psnr(a, b) == pytest.approx(20 * math.log10(255))
    rel = relative_error(a, b)
    assert rel == pytest.approx(np.linalg.norm(b - a) / np.linalg.norm(a))
    assert psnr_from_relative_error(rel, np.linalg.norm(a), a.size) == pytest.approx(psnr(a, b))
    assert relative_error(np.zeros(3), np.zeros(3)) == 0.0


@pytest.mark.parametrize("fraction,elapsed,text", [
    (0.0, 10.0, "ETA ?"), (0.005, 10.0, "ETA ?"), (0.5, 0.5, "ETA ?"), (0.5, 30.0, "ETA 30s"),
    (0.25, 60.0, "ETA 3m00s"), (0.1, 1000.0, "ETA 2h30m"), (1.0, 5.0, "ETA 0s")])
def test_eta_text_extrapolates_linearly(fraction, elapsed, text):
    assert eta_text(fraction, elapsed) == text


def test_with_eta_appends_once_and_keeps_cancellation(monkeypatch):
    import ttcore.progress as pr
    clock = iter([100.0, 130.0, 160.0])
    monkeypatch.setattr(pr.time, "perf_counter", lambda: next(clock))
    seen = []
    cb = with_eta(lambda f, m: seen.append(m) or f < 0.9)
    assert with_eta(cb) is cb and with_eta(None) is None
    report(cb, 0.5, "half")
    assert seen == ["half (ETA 30s)"]
    with pytest.raises(Cancelled):
        report(cb, 0.95, "nearly")
