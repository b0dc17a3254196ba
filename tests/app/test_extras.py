"""What a plain ``pip install ttbtf`` lacks is said in one line, with the extra to install."""

from __future__ import annotations

import sys

import pytest

from ttbtf_app import _extras

TINY = ["--size", "8", "--views", "0:81:10", "--lights", "0:81:10"]


def _hide(monkeypatch: pytest.MonkeyPatch, *names: str) -> None:
    for name in names:
        monkeypatch.setitem(sys.modules, name, None)   # as if not installed


def test_missing_modules_are_named_with_their_extra(monkeypatch):
    assert _extras.missing("gui") == [] and _extras.install_hint("charts", "x") is None
    _hide(monkeypatch, "pyvistaqt", "superqt")
    assert _extras.missing("gui") == ["superqt", "pyvistaqt"]
    assert _extras.install_hint("gui", "the app") == (
        "the app needs superqt, pyvistaqt: install with pip install 'ttbtf[gui]'")


def test_the_gui_without_its_libraries_says_what_to_install(monkeypatch, capsys):
    from ttbtf_app.gui import main

    _hide(monkeypatch, "PySide6")
    assert main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("ttbtf-gui: error: the desktop app needs PySide6: install with pip install "
                   "'ttbtf[gui]'")


@pytest.mark.parametrize("platform", [None, "xcb", "wayland"])
def test_the_gui_without_a_display_says_so_in_one_line(monkeypatch, capsys, platform):
    from ttbtf_app import gui

    monkeypatch.setattr(sys, "platform", "linux")
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    if platform is None:
        monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    else:
        monkeypatch.setenv("QT_QPA_PLATFORM", platform)
    assert gui.main([]) == 2                  # before any QApplication: Qt would abort
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no display" in err and "xvfb-run" in err, err


def test_a_display_or_an_explicit_platform_is_left_to_qt(monkeypatch):
    from ttbtf_app import gui

    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    monkeypatch.setenv("DISPLAY", ":99")
    assert gui._display_problem() is None
    monkeypatch.delenv("DISPLAY")
    monkeypatch.setenv("QT_QPA_PLATFORM", "offscreen")
    assert gui._display_problem() is None
    monkeypatch.setattr(sys, "platform", "darwin")
    monkeypatch.delenv("QT_QPA_PLATFORM")
    assert gui._display_problem() is None


def test_table1_charts_without_matplotlib_are_refused_before_any_work(monkeypatch, capsys,
                                                                      tmp_path):
    import ttbtf_app.cli as cli

    worked = []
    monkeypatch.setattr(cli.common, "open_input", lambda *a, **k: worked.append(1))
    _hide(monkeypatch, "matplotlib")
    code = cli.main(["bench", "table1", *TINY, "--materials", "ribbed_pullover", "--out",
                     str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "matplotlib: install with pip install 'ttbtf[charts]'" in err and "--no-charts" in err
    assert worked == [] and not (tmp_path / "r").exists()


BLOCK = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}")
sys.meta_path.insert(0, _Block())
from ttbtf_app.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_the_command_line_needs_no_gui_or_chart_library(tmp_path):
    import subprocess
    from pathlib import Path

    blocked = {"matplotlib", "qtpy", "PySide6", "superqt", "pyvista", "pyvistaqt", "vtk",
               "vtkmodules"}
    code = BLOCK.format(blocked=blocked)
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "m.ttbtf"

    def ttbtf(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-c", code, *args], cwd=root, text=True,
                              capture_output=True, timeout=300, check=False)

    for args in (["compress", *TINY, "-q", "-o", str(out)], ["info", str(out)],
                 ["decode", str(out), "--slice", "1,1", "-o", str(tmp_path / "s.png")],
                 ["bench", "table1", *TINY, "--materials", "ribbed_pullover", "--no-sweep", "-q",
                  "--out", str(tmp_path / "r")]):
        r = ttbtf(*args)
        assert r.returncode == 0, (args, r.stderr)
    r = ttbtf("bench", "table1", *TINY, "--materials", "ribbed_pullover", "--out", str(tmp_path / "r2"))
    assert r.returncode == 2 and "ttbtf[charts]" in r.stderr and len(r.stderr.splitlines()) == 1
