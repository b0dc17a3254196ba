"""Squared norms and differences in float64, read in chunks (no full-size temporary)."""

from __future__ import annotations

import math

import numpy as np

from ..progress import ProgressCallback, report

__all__ = ["CHUNK", "relative_difference", "sq_diff", "sq_norm"]

#: Values converted to float64 at a time (32 MB).
CHUNK = 1 << 22


def sq_norm(a: np.ndarray, progress: ProgressCallback | None = None, *,
            chunk: int | None = None, what: str = "measuring ||A||") -> float:
    """``||a||_F^2`` accumulated in float64, ``chunk`` values at a time (default
    :data:`CHUNK`).

    Every chunk is converted into one reused float64 buffer (``8 min(a.size, chunk)``
    bytes) and summed with a dot product, so any dtype (uint8 included) is read without a
    full-size copy. ``progress`` (optional, may cancel) is called after every chunk.
    """
    chunk = CHUNK if chunk is None else chunk
    flat = a.reshape(-1)
    total = 0.0
    buf = np.empty(min(flat.size, chunk), dtype=np.float64)
    nblk = -(-flat.size // chunk)
    for k, s in enumerate(range(0, flat.size, chunk)):
        p = buf[:min(chunk, flat.size - s)]
        np.copyto(p, flat[s:s + chunk], casting="unsafe")
        total += float(np.dot(p, p))
        if progress is not None:
            report(progress, (k + 1) / nblk, what)
    return total


def sq_diff(a: np.ndarray, b: np.ndarray) -> float:
    """``||a - b||_F^2`` accumulated in float64, chunk by chunk (shapes must match)."""
    fa, fb = a.reshape(-1), b.reshape(-1)
    total = 0.0
    for s in range(0, fa.size, CHUNK):
        d = fa[s:s + CHUNK].astype(np.float64) - fb[s:s + CHUNK].astype(np.float64)
        total += float(np.dot(d, d))
    return total


def relative_difference(self_sq: float, cross: float, other_sq: float, ref: float) -> float:
    """``||X - Y|| / ref`` from the inner products ``<X,X>``, ``<X,Y>``, ``<Y,Y>``.

    How a storage cast's error is measured without the dense tensor: with the
    inner products in float64 the cancellation leaves ~1e-15 relative precision
    on ``||X - Y||^2``, ample for float16's ~1e-7. Returns 0 when ``ref`` is 0.
    """
    diff2 = self_sq - 2.0 * cross + other_sq
    return math.sqrt(max(0.0, diff2)) / ref if ref else 0.0
