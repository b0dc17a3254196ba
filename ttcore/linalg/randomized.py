"""The adaptive randomized range finder: a truncation of a matrix too large for a Gram.

:func:`range_finder` builds an orthonormal basis block by block (blocked QB) and
measures, never estimates, the energy it leaves out. :mod:`ttcore.linalg.truncation`
uses it for a short side above its Gram limit, and gives it up for the Gram
(:class:`GramCheaper`) once its rank grows past a fraction of the short side, where one
Gram pass costs less than the range finder's further passes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg

from .._validate import check_memory
from ..progress import ProgressCallback, report
from . import operands
from .norms import sq_norm
from .operands import orthonormalize, residual_energy
from .truncated import Truncation

__all__ = ["GramCheaper", "range_finder"]

log = logging.getLogger(__name__)


def _orth_against(y: np.ndarray, q: np.ndarray | None) -> np.ndarray:
    """Orthonormal basis of ``y`` after removing its part in ``range(q)`` (twice, for stability)."""
    if q is not None and q.shape[1]:
        for _ in range(2):
            y = y - q @ (q.T @ y)
    return np.linalg.qr(y)[0]


class GramCheaper(Exception):
    """Raised by :func:`range_finder` (``gram_fallback``) when its rank has grown past
    :data:`GIVE_UP_FRACTION` of the short side and a Gram of that side fits in memory."""


#: The range finder gives up for the Gram when its next rank would exceed this fraction of
#: the short side ``s``: its passes then cost more than one Gram pass (``m s^2``).
GIVE_UP_FRACTION = 1 / 6


def range_finder(mat: Any, norm2: float | None, rel: float, max_rank: int | None,
                 dtype: np.dtype, gdtype: np.dtype, progress: ProgressCallback | None,
                 label: str, power: int = 1, block: int = 256,
                 gram_fallback: Callable[[], bool] | None = None) -> Truncation:
    """Adaptive randomized range finder (blocked QB with an exact error indicator).

    Builds an orthonormal ``Q`` block by block (Gaussian test matrix, ``power``
    subspace iterations, re-orthogonalised against the previous blocks) until
    ``||M||^2 - ||Q^T M||^2`` - the energy outside ``range(Q)``, exact because
    ``Q`` is orthonormal - is at most half the budget, then truncates
    ``B = Q^T M`` optimally with a small SVD. The discarded energy is
    ``(||M||^2 - ||B||^2) + sum of the dropped singular values of B squared``:
    both terms are measured, neither is estimated. Used when the short side is
    too large for a Gram matrix (the full-size BTF's second unfolding).

    ``gram_fallback``: a callable that returns whether a Gram of the short side fits in
    memory; when given, the finder raises :class:`GramCheaper` (having measured nothing
    it keeps) instead of growing its rank past ``GIVE_UP_FRACTION`` of the short side -
    there a near-full-rank unfolding is cheaper by its Gram, and the finder's
    ``O(k (m + n))`` workspace may not fit at all.
    """
    m, n = mat.shape
    s = min(m, n)
    k_cap = s if max_rank is None else min(s, max_rank + max(16, max_rank // 10))
    def plan(k: int, step: int) -> None:
        # Q and B at rank k + step, the new block's temporaries, the final SVD of B
        kk = k + step
        work = gdtype.itemsize * (kk * (m + n) * 2 + 4 * step * (m + n) + kk * kk
                                  + 2 * operands.block_elems(m * n))
        check_memory(int(work), f"{label} (randomized range finder, rank {kk})")
    if norm2 is None:
        norm2 = sum(sq_norm(blk) for _, _, blk in mat.col_blocks(gdtype))
    allowance = rel * norm2
    rng = np.random.default_rng(0x5EED)
    q: np.ndarray | None = None
    b_rows: list[np.ndarray] = []
    captured = 0.0
    step = min(block, k_cap)

    def tick() -> None:
        k_now = 0 if q is None else q.shape[1]
        report(progress, 0.9 * min(1.0, k_now / max(1, k_cap)), f"{label}: range finder, "
               f"rank {k_now}")

    while True:
        plan(0 if q is None else q.shape[1], step)  # refused before it allocates
        y = mat.matmul(rng.standard_normal((n, step)).astype(gdtype), tick)
        for _ in range(power):
            y = _orth_against(y, q)
            y = mat.matmul(_orth_against(mat.rmatmul(y, tick), None), tick)
        qi = _orth_against(y, q)
        bi = mat.rmatmul(qi, tick).T  # Q_i^T M
        q = qi if q is None else np.hstack([q, qi])
        b_rows.append(bi)
        captured += sq_norm(bi)
        k = q.shape[1]
        outside = max(0.0, norm2 - captured)
        log.debug("%s: range finder rank %d, energy outside %.3g (budget %.3g)", label, k,
                  outside, allowance)
        if outside <= 0.5 * allowance or k >= k_cap:
            break
        step = min(k_cap - k, 2 * step)
        if gram_fallback is not None and k + step > GIVE_UP_FRACTION * s and gram_fallback():
            log.info("%s: range finder at rank %d of the short side %d, energy outside %.3g "
                     "of %.3g allowed: the Gram instead", label, k, s, outside, allowance)
            raise GramCheaper(k)
    bmat = np.vstack(b_rows)
    del b_rows
    ub, sb, vbt = scipy.linalg.svd(bmat, full_matrices=False, check_finite=False)
    del bmat
    sb2 = sb.astype(np.float64) ** 2
    outside = max(0.0, norm2 - captured)
    tails = outside + (np.sum(sb2) - np.cumsum(sb2))  # discarded at rank 1, 2, ...
    fits = np.flatnonzero(tails <= allowance)
    r = int(fits[0]) + 1 if fits.size else len(sb)
    capped = False
    if max_rank is not None and r > max_rank:
        r, capped = max_rank, True
    u = orthonormalize(q @ ub[:, :r]) if gdtype == np.float32 else q @ ub[:, :r]
    c = (sb[:r, None] * vbt[:r]).astype(dtype)
    u = np.ascontiguousarray(u, dtype=dtype)
    discarded = float(outside + np.sum(sb2[r:]))
    if gdtype == np.float32:  # norm2 - captured cancels: measure the residual itself
        resid = residual_energy(mat, u, c, gdtype, wide=True)
        discarded = discarded if resid is None else resid
    report(progress, 1.0, f"{label}: rank {r}")
    return Truncation(u, c, norm2, max(0.0, norm2 - discarded), capped and discarded > allowance,
                      "rand32" if gdtype == np.float32 else "rand64", sq_norm(c))
