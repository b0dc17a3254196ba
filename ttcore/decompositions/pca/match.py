"""PCA(1) and PCA(2) matched to a reference result (Table 1), and the PCA's sweep.

Both come from one truncated SVD: its leading ``k`` components are the best rank-``k``
factorisation, so every candidate is a prefix (:meth:`MatrixSVD.truncated`) - no further pass
over the dense data except to measure errors.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from ...methods import Matched, Swept
from ...progress import ProgressCallback, report, scaled
from .svd import pca
from .value import MatrixSVD, unfolding

__all__ = ["DEFAULT_RATIO_POINTS", "match_pca", "sweep_pca"]

#: Compression ratios (vs 8-bit data) of the PCA's sweep.
DEFAULT_RATIO_POINTS: tuple[float, ...] = (200.0, 100.0, 50.0, 25.0, 12.0, 6.0)


def _predicted(dec: MatrixSVD) -> np.ndarray:
    """Predicted relative error of the leading ``k`` components, ``k = 1 .. K`` (from the
    coefficients' energies; float32 storage-free)."""
    c = np.asarray(dec.coefs[0])
    cum = np.cumsum(np.einsum("ij,ij->i", c, c, dtype=np.float64))
    norm2 = float(dec.norm or 0.0) ** 2
    return np.sqrt(np.clip(norm2 - cum, 0.0, None) / norm2) if norm2 > 0 else np.zeros_like(cum)


def match_pca(array: np.ndarray, *, order: tuple[int, ...], target_error: float,
              target_nbytes: int, storage: str, measure: Callable[[Any], Mapping[str, float]],
              progress: ProgressCallback | None, steps: int = 10) -> tuple[Matched, Matched]:
    """PCA(1), the fewest components whose measured error is at most ``target_error``, and
    PCA(2), the most components within ``target_nbytes`` at ``storage`` - none when one
    component is larger than that (see :func:`ttcore.codec.match`); ``order`` is unused (the
    unfolding is (x, y, c) x (v, l))."""
    t0 = time.perf_counter()
    _, rows, cols, _ = unfolding(array.shape, 3, None)
    full = min(math.prod(rows), math.prod(cols))
    per = (math.prod(rows) + math.prod(cols)) * np.dtype(storage).itemsize  # one component
    k2 = min(target_nbytes // per, full)
    dec = None
    if k2 >= 1:     # PCA(2)'s SVD first: PCA(1) is usually a prefix of it (one pass)
        report(progress, 0.05, f"PCA with {k2} components")
        dec = pca(array, components=k2, progress=scaled(progress, 0.05, 0.3))
    if dec is None or _predicted(dec)[-1] > 0.8 * target_error:
        # PCA(1) needs more components (kept with a margin): one SVD holding both
        report(progress, 0.3, f"PCA at eps {0.8 * target_error:.3g}")
        big = pca(array, eps=0.8 * target_error, progress=scaled(progress, 0.3, 0.5))
        dec = big if dec is None or big.ranks[0] > dec.ranks[0] else dec
    t_svd = time.perf_counter() - t0
    top = dec.ranks[0]
    k2 = min(k2, top)
    measured: dict[int, Mapping[str, float]] = {}

    def errors(k: int) -> Mapping[str, float]:
        if k not in measured:
            report(progress, 0.6 + 0.3 * min(1.0, len(measured) / 6),
                   f"measuring PCA with {k} components")
            measured[k] = measure(dec.truncated(k))
        return measured[k]

    def accurate(k: int) -> bool:
        return errors(k)["relative_error"] <= target_error

    # PCA(1): the predicted error, then confirmed (and grown) with measured errors
    pred = _predicted(dec)
    fits = np.flatnonzero(pred <= target_error)
    hi = int(fits[0]) + 1 if fits.size else top
    lo = hi - 1
    while not accurate(hi) and hi < top:
        lo, hi = hi, min(top, hi + max(1, hi // 10))
    for _ in range(steps):
        if hi - lo <= 1:
            break
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if accurate(mid) else (mid, hi)
    stats = {"errors_measured": len(measured), "pca1_meets_target": accurate(hi)}
    first, second = (Matched(dec.truncated(k), t_svd, errors(k), {"components": k},
                             dict(stats)) for k in (hi, k2))
    return first, second


def sweep_pca(array: np.ndarray, *, points: Sequence[float], progress: ProgressCallback | None
              ) -> Iterator[Swept]:
    """For each compression ratio in ``points`` (vs 8-bit data, float16 coefficients) the
    most components within it, all prefixes of one SVD (T_D: that SVD's time)."""
    _, rows, cols, _ = unfolding(array.shape, 3, None)
    per = 2 * (math.prod(rows) + math.prod(cols))
    picks: dict[int, float] = {}
    for ratio in sorted({float(r) for r in points}, reverse=True):
        k = min(int(array.size / ratio) // per, min(math.prod(rows), math.prod(cols)))
        if k >= 1 and k not in picks:
            picks[k] = ratio
    if not picks:
        return
    report(progress, 0.0, f"PCA with {max(picks)} components")
    t0 = time.perf_counter()
    dec = pca(array, components=max(picks), progress=scaled(progress, 0.0, 0.9))
    t = time.perf_counter() - t0
    for k, ratio in picks.items():
        yield Swept(f"PCA 1:{ratio:g}", dec.truncated(k), t, {"components": k},
                    {"sweep": "prefixes of one SVD"})
