"""A tiny on-disk cache of converted or generated arrays (``.npy`` files).

Shared by the synthetic materials and the dataset readers. Files are written
atomically (a temporary file in the same folder, then :func:`os.replace`), so a
crash or a cancelled job never leaves a half-written entry under the final
name, and they are memory-mapped on read.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_save_npy", "cache_dir", "load_npy"]

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """The cache folder: env ``TTBTF_CACHE_DIR``, else ``~/.cache/ttbtf`` (not created here)."""
    env = os.environ.get("TTBTF_CACHE_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "ttbtf"


def atomic_save_npy(path: str | os.PathLike[str], array: np.ndarray) -> Path:
    """Write ``array`` to ``path`` as ``.npy`` so that readers see all of it or nothing.

    The parent folder is created if needed. On any failure the temporary file is
    removed and the exception propagates.

    Returns
    -------
    pathlib.Path
        The final path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.save(fh, array, allow_pickle=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def load_npy(path: str | os.PathLike[str], mmap: bool = True) -> np.ndarray | None:
    """Read a cached ``.npy`` (read-only memory map by default).

    Returns
    -------
    numpy.ndarray or None
        ``None`` when the file is missing or unreadable (truncated, bad header,
        pickled objects); the caller then rebuilds the entry. Shape and dtype
        checks are the caller's business.
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        log.warning("ignoring unreadable cache file %s (%s)", path, exc)
        return None
