"""The ttbtf desktop application (qtpy + PySide6, VTK through pyvistaqt).

``ttbtf-gui [PATH] [--screenshot OUT.png [--compress METHOD[,METHOD...]|all]]``
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Any

__all__ = ["build_parser", "main"]

log = logging.getLogger(__name__)


def _methods_arg(text: str) -> list[str]:
    """``--compress``: method names separated by commas, or ``all``."""
    import ttcore

    known = ttcore.methods.names()
    names = list(known) if text == "all" else [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown method {', '.join(bad) or repr(text)}; "
                                         f"choose from {', '.join(known)} or all")
    return names


def _size_arg(text: str) -> tuple[int, int] | str:
    """``--window-size``: ``WxH`` in pixels, or ``min``."""
    if text == "min":
        return text
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"window size must be WxH (e.g. 1600x1000) or min, "
                                         f"got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"window size must be positive, got {text!r}")
    return w, h


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ttbtf-gui``."""
    import ttcore

    labels = ", ".join(m.label for m in ttcore.methods.all_methods())
    p = argparse.ArgumentParser(
        prog="ttbtf-gui",
        description=f"Explore a BTF, compress it ({labels}), compare the results.")
    p.add_argument("path", nargs="?", help="BTF (UBO2003 zip/folder, image stack) or .ttbtf "
                   "file to open; default: the built-in material")
    p.add_argument("--screenshot", metavar="OUT.png",
                   help="open, render, save a screenshot of the whole window and exit")
    p.add_argument("--compress", type=_methods_arg, metavar="METHODS",
                   help="with --screenshot: first run these methods (comma-separated names, or "
                        "all) with the default settings")
    p.add_argument("--size", type=int, default=None,
                   help="texels per side of the built-in/synthetic material")
    p.add_argument("--settings", metavar="FILE.ini", help="use this settings file")
    p.add_argument("--window-size", metavar="WxH", type=_size_arg,
                   help="open the window at this size in pixels (e.g. 1600x1000; 'min': the "
                        "smallest size it allows)")
    p.add_argument("--timeout", type=float, default=600.0,
                   help="with --screenshot: give up after this many seconds (exit 1)")
    return p


class _ScreenshotRun:
    """Drives ``--screenshot``: wait for the dataset, the jobs and a frame, then grab."""

    def __init__(self, window: Any, out: str, compress: str | None, app: Any) -> None:
        self.window, self.out, self.compress, self.app = window, out, compress, app
        self.code = 1
        self.jobs: list[Any] = []
        window.dataset_changed.connect(self._loaded)
        window.error_shown.connect(self._failed)

    def _loaded(self) -> None:
        w = self.window
        w.dataset_changed.disconnect(self._loaded)
        if self.compress:
            w.compression.restore({})  # the default settings, whatever was remembered
            w.compression.set_methods(self.compress)
            self.jobs = w.run_jobs()
            w.controller.jobs.finished.connect(self._job_done)
        else:
            self._wait_frame()

    def _job_done(self, _job: Any) -> None:
        jobs = self.window.controller.jobs
        if not jobs.active():
            jobs.finished.disconnect(self._job_done)
            self._wait_frame()

    def _wait_frame(self) -> None:
        self.window.frame_shown.connect(self._grab)
        self.window.display.request_frame()

    def _grab(self) -> None:
        from qtpy.QtCore import QTimer

        self.window.frame_shown.disconnect(self._grab)
        QTimer.singleShot(300, self._save)  # let the charts and the table settle

    def _settled(self) -> bool:
        """No newer frame is wanted or on its way (a caption that grew refits the camera,
        and in scene mode a moved camera asks for a frame)."""
        w = self.window
        return not (w.display.frame_task.busy or w.display.scene.stale
                    or w.viewports.frame_pending())

    def _save(self) -> None:
        self.app.processEvents()
        if not self._settled():
            self.window.frame_shown.connect(self._grab)  # grab the newer frame instead
            return
        self.window.viewports.scene.render()
        ok = self.window.grab().save(self.out)
        self.code = 0 if ok else 1
        if not ok:
            print(f"ttbtf-gui: cannot write {self.out}", file=sys.stderr)
        self.window.close()

    def _failed(self, message: str) -> None:
        print(f"ttbtf-gui: {message}", file=sys.stderr)
        self.code = 1
        self.window.close()


def _display_problem() -> str | None:
    """Why Qt could not open a window here, said before Qt aborts the process; None if it can.

    On Linux Qt's default platforms need an X11 or Wayland display; with neither (a remote shell,
    a container) Qt prints several lines and aborts (exit 134). Other platforms, an explicit
    ``QT_QPA_PLATFORM`` other than xcb/wayland (``offscreen``, ``vnc``...) and ``--screenshot``
    under Xvfb are left to Qt.
    """
    if not sys.platform.startswith("linux"):
        return None
    platform = os.environ.get("QT_QPA_PLATFORM", "").split(":")[0].strip()
    if platform not in ("", "xcb", "wayland", "wayland-egl"):
        return None
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    return ("no display to open a window on (neither DISPLAY nor WAYLAND_DISPLAY is set): run "
            "it in a desktop session, under xvfb-run, or with QT_QPA_PLATFORM=offscreen")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ttbtf-gui``; returns the process exit code."""
    args = build_parser().parse_args(argv)
    from ttbtf_app._extras import install_hint

    hint = install_hint("gui", "the desktop app")
    if hint is not None:            # a plain 'pip install ttbtf': say what to add, no traceback
        print(f"ttbtf-gui: error: {hint}", file=sys.stderr)
        return 2
    problem = _display_problem()
    if problem is not None:
        print(f"ttbtf-gui: error: {problem}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from qtpy.QtCore import QTimer
    from qtpy.QtWidgets import QApplication

    from . import dialogs
    from .settings import Settings
    from .window import MainWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("ttbtf-gui")
    app.setOrganizationName("ttbtf")
    window = MainWindow(Settings(args.settings) if args.settings else None, size=args.size)
    if args.window_size == "min":
        window.resize(window.minimumSize())
    elif args.window_size:
        window.resize(*args.window_size)
    run = None
    if args.screenshot:
        dialogs.show_error = lambda parent, title, message: None  # reported on stderr instead
        run = _ScreenshotRun(window, args.screenshot, args.compress, app)

        def timeout() -> None:
            print(f"ttbtf-gui: gave up after {args.timeout:.0f} s", file=sys.stderr)
            dialogs.ask_yes_no = lambda *a: True  # cancel whatever still runs, then exit 1
            window.close()

        QTimer.singleShot(int(args.timeout * 1000), timeout)
    window.show()
    if args.path:
        window.open_path(args.path)
    else:
        window.open_default()
    app.exec()
    return run.code if run is not None else 0


if __name__ == "__main__":
    sys.exit(main())
