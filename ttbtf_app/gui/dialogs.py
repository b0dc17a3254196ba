"""Every modal dialog of the app, behind a small function tests can monkeypatch."""

from __future__ import annotations

from qtpy.QtWidgets import QFileDialog, QMessageBox, QWidget

__all__ = ["ask_yes_no", "get_open_path", "get_save_path", "show_error", "show_info"]

OPEN_FILTER = ("BTF or compressed file (*.ttbtf *.zip);;Compressed BTF (*.ttbtf);;"
               "UBO2003 zip (*.zip);;All files (*)")


def get_open_path(parent: QWidget | None, folder: str, caption: str = "Open BTF",
                  filter: str = OPEN_FILTER) -> str | None:  # noqa: A002
    """A file to open, or None when the user cancelled."""
    path, _ = QFileDialog.getOpenFileName(parent, caption, folder, filter)
    return path or None


def get_open_folder(parent: QWidget | None, folder: str,
                    caption: str = "Open BTF folder or image stack") -> str | None:
    """A folder to open, or None."""
    path = QFileDialog.getExistingDirectory(parent, caption, folder)
    return path or None


def get_save_path(parent: QWidget | None, suggested: str, caption: str,
                  filter: str) -> str | None:  # noqa: A002
    """A file name to save to, or None."""
    path, _ = QFileDialog.getSaveFileName(parent, caption, suggested, filter)
    return path or None


def ask_yes_no(parent: QWidget | None, title: str, question: str) -> bool:
    """True when the user answered Yes."""
    answer = QMessageBox.question(parent, title, question,
                                  QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                                  QMessageBox.StandardButton.No)
    return answer == QMessageBox.StandardButton.Yes


def show_error(parent: QWidget | None, title: str, message: str) -> None:
    """Tell the user something failed and why."""
    QMessageBox.critical(parent, title, message)


def show_info(parent: QWidget | None, title: str, message: str) -> None:
    QMessageBox.information(parent, title, message)
