"""One wrapper over QSettings: typed reads, the recent-files list, and a test hook."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, TypeVar

from qtpy.QtCore import QByteArray, QSettings

__all__ = ["Settings"]

T = TypeVar("T")

#: Environment variable naming an INI file to use instead of the user's settings (tests, demos).
SETTINGS_ENV = "TTBTF_SETTINGS"
MAX_RECENT = 8


class Settings:
    """Application settings.

    Every read passes ``type=`` so a fresh process gets ``bool``/``int``/``float`` back
    instead of the strings an INI file stores.

    Parameters
    ----------
    path
        INI file to use; default: ``$TTBTF_SETTINGS`` if set, else the platform's user
        settings for organisation "ttbtf", application "ttbtf-gui".
    """

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        path = path if path is not None else os.environ.get(SETTINGS_ENV)
        if path:
            self._q = QSettings(os.fspath(path), QSettings.Format.IniFormat)
        else:
            self._q = QSettings(QSettings.Format.IniFormat, QSettings.Scope.UserScope,
                                "ttbtf", "ttbtf-gui")

    @property
    def file_name(self) -> str:
        return str(self._q.fileName())

    def get(self, key: str, default: T, type: type[T]) -> T:  # noqa: A002
        """Read ``key`` as ``type`` (bool, int, float or str); ``default`` when absent or bad."""
        if not self._q.contains(key):
            return default
        try:
            value = self._q.value(key, default, type=type)
        except (TypeError, ValueError):
            return default
        return value if isinstance(value, type) else default

    def set(self, key: str, value: Any) -> None:
        self._q.setValue(key, value)

    def get_bytes(self, key: str) -> QByteArray | None:
        """Window geometry/state blobs."""
        if not self._q.contains(key):
            return None
        value = self._q.value(key, None, type=QByteArray)
        return value if isinstance(value, QByteArray) and not value.isEmpty() else None

    def get_json(self, key: str, default: Any) -> Any:
        """Structured values are stored as JSON text (INI files keep no list types)."""
        text = self.get(key, "", str)
        if not text:
            return default
        try:
            return json.loads(text)
        except ValueError:
            return default

    def set_json(self, key: str, value: Any) -> None:
        self._q.setValue(key, json.dumps(value))

    # ---- recent files --------------------------------------------------------------
    def recent_files(self) -> list[str]:
        files = self.get_json("recent/files", [])
        return [f for f in files if isinstance(f, str)][:MAX_RECENT]

    def add_recent(self, path: str) -> list[str]:
        path = os.path.abspath(path)
        files = [path] + [f for f in self.recent_files() if f != path]
        self.set_json("recent/files", files[:MAX_RECENT])
        return files[:MAX_RECENT]

    def sync(self) -> None:
        self._q.sync()

    # ---- the folder file dialogs start in ------------------------------------------
    def last_folder(self) -> str:
        return self.get("files/last_folder", str(Path.home()), str)

    def remember_folder(self, path: str | os.PathLike[str]) -> None:
        p = Path(path)
        self.set("files/last_folder", str(p if p.is_dir() else p.parent))
