"""The ttbtf desktop application (qtpy + PySide6, VTK through pyvistaqt)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ttbtf-gui``; returns the process exit code."""
    print("ttbtf-gui: the desktop application is not built yet", file=sys.stderr)
    return 1
