"""Eigenpairs of Gram matrices for the truncation ladder, and the rank a tail budget allows.

:func:`eigh_desc` gives the leading eigenpairs of a symmetric PSD matrix in descending order:
a randomized subspace iteration for large matrices whose needed rank is a small part of the
size, a full LAPACK ``eigh`` otherwise; :func:`refine` sharpens float32 eigenpairs on the
float64 Gram they came from; :func:`select_rank` is the smallest rank whose predicted tail fits
a budget. Used by :mod:`ttcore.linalg.truncation`, which measures the energy the chosen basis
keeps (the eigenvalues only propose a rank).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = ["PARTIAL_EIGH_MIN", "PARTIAL_K_MIN", "eigh_desc", "next_subspace", "refine",
           "select_rank", "subspace_eigh"]

#: Gram matrices at least this large get a randomized partial eigensolver first.
PARTIAL_EIGH_MIN = 1024
#: The smallest subspace the partial eigensolver starts with.
PARTIAL_K_MIN = 64


def select_rank(eigvals_desc: np.ndarray, norm2: float, allowance: float,
                 max_rank: int | None) -> tuple[int, bool]:
    """Smallest rank whose predicted tail energy fits ``allowance``; whether the cap bound."""
    lam = np.clip(eigvals_desc.astype(np.float64), 0.0, None)
    kept = np.cumsum(lam)
    tail = norm2 - kept  # tail[r-1] = predicted energy discarded at rank r
    fits = np.flatnonzero(tail <= allowance)
    r = int(fits[0]) + 1 if fits.size else lam.size
    r = max(1, r)
    capped = False
    if max_rank is not None and r > max_rank:
        r, capped = max_rank, True
    return r, capped


def subspace_eigh(gram: np.ndarray, k: int, iters: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Top-``k`` eigenpairs of a symmetric PSD matrix by randomized subspace iteration.

    Rayleigh-Ritz (in float64) on the subspace after ``iters`` power steps (in the Gram's
    dtype); Ritz values never exceed the true eigenvalues, so a tail predicted from them
    errs on the safe side. Deterministic (fixed seed). The vectors are float64.
    """
    s = gram.shape[0]
    rng = np.random.default_rng(0x5EED)

    def orth(y: np.ndarray) -> np.ndarray:  # in the Gram's dtype (numpy's qr works in float64)
        return scipy.linalg.qr(y, mode="economic", overwrite_a=True, check_finite=False)[0]

    q = orth(gram @ rng.standard_normal((s, k)).astype(gram.dtype))
    for _ in range(iters):
        q = orth(gram @ q)
    # Rayleigh-Ritz in float64 (the Gram upcast in row blocks): in float32 it leaked 1.45 %
    # more energy into the tail at the same rank than the exact eigenvectors (a 3648-wide
    # Gram at rank 516, 64 x 64 corduroy; more power steps did not help), in float64 0.006 %
    q = orth(q.astype(np.float64))
    gq = np.empty_like(q)
    for a in range(0, s, 1024):
        gq[a:a + 1024] = gram[a:a + 1024].astype(np.float64) @ q
    t = q.T @ gq
    t = (t + t.T) * 0.5
    lam, w = scipy.linalg.eigh(t, check_finite=False)
    return lam[::-1], q @ w[:, ::-1]


def next_subspace(lam: np.ndarray, norm2: float, allowance: float, s: int) -> int:
    """The next subspace size after ``k = lam.size`` Ritz values could not hold the rank.

    The energy left beyond the subspace (``norm2`` minus the Ritz values, minus the
    allowance) must be covered by the eigenvalues after ``k``. Each is at most the last Ritz
    value (a lower bound on how many are needed); a power law fitted to the Ritz values
    ``k/2 .. 3k/4`` (the converged ones) and extrapolated gives an estimate, taken with 10 %
    to spare (with fewer than 4 of them to fit: ``2 k``). Doubling instead (the earlier rule) overshot: the 64 x 64 corduroy's second
    right-to-left step (a 3078-wide Gram at rank 448) ran at ``k = 768`` after 384, 2.1 s
    against 1.4 s at 576, and its third (1344 wide) ran two subspaces before the full
    ``eigh`` it needed. At least ``1.25 k``.
    """
    k = lam.size
    lam = np.clip(lam.astype(np.float64), 0.0, None)
    need = norm2 - float(np.sum(lam)) - allowance
    floor = 1e-300 * max(norm2, 1.0)
    more = need / max(float(lam[-1]), floor)  # at least this many more
    lo, hi = k // 2, (3 * k) // 4
    least = max(int(math.ceil(1.25 * k)), int(math.ceil((k + max(0.0, more)) / 0.8)))
    if hi - lo < 4 or lam[hi - 1] <= floor:  # too few Ritz values to fit: double
        return max(2 * k, least)
    i = np.arange(lo, hi) + 1.0
    p = -np.polyfit(np.log(i), np.log(np.maximum(lam[lo:hi], floor)), 1)[0]
    j = np.arange(k + 1, s + 1, dtype=np.float64)
    cum = np.cumsum(lam[hi - 1] * (j / hi) ** -max(p, 0.0))
    fits = np.flatnonzero(cum >= need)
    est = k + 1 + int(fits[0]) if fits.size else s
    return max(least, int(math.ceil(1.1 * est / 0.8)))


def eigh_desc(gram: np.ndarray, norm2: float, allowance: float, max_rank: int | None,
               full: bool = False) -> tuple[np.ndarray, np.ndarray, bool]:
    """Eigenpairs of the Gram matrix in descending order, possibly only the leading ones.

    For large matrices whose needed rank is a small part of the size, a
    randomized subspace iteration (a few GEMMs) replaces the full ``eigh``
    (whose tridiagonalisation is slow, memory-bound BLAS-2). The subspace is
    first ``s / 8`` and must hold the predicted rank with 20% to
    spare (at most s / 4); beyond that a subspace iteration costs about as much as the full
    ``eigh`` (measured at ``s = 2349``: 16 s for ``k = s / 2`` and for the full
    ``eigh``, 4-6 s for ``s / 8`` and ``s / 4``). After a subspace too small, the next one
    is sized from the energy it left out and the decay of its Ritz values
    (:func:`next_subspace`), so a rank near ``s / 2`` goes to the full ``eigh`` at once
    instead of through two subspace iterations first. Returns ``(lam, vec, partial)``.
    """
    s = gram.shape[0]
    if not full and s >= PARTIAL_EIGH_MIN:
        k = max(PARTIAL_K_MIN, s // 8)
        while 4 * k <= s:
            lam, vec = subspace_eigh(gram, k)
            r, capped = select_rank(lam, norm2, allowance, max_rank)
            if r <= 0.8 * k:
                return lam, vec, True
            k = next_subspace(lam, norm2, allowance, s)
    lam, vec = scipy.linalg.eigh(gram, overwrite_a=not full, check_finite=False, driver="evd")
    return lam[::-1], vec[:, ::-1], False


def refine(gram64: np.ndarray | None, eig: tuple[np.ndarray, np.ndarray, bool], norm2: float,
            allowance: float, max_rank: int | None) -> tuple[np.ndarray, np.ndarray, bool]:
    """Float32 eigenpairs sharpened on the float64 Gram they came from (``None``: as they are).

    One power step and a Rayleigh-Ritz in float64 on the leading ``r + max(16, r / 4)``
    float32 eigenvectors (``r`` the rank they predict): ``2 s^2 k`` flops, against the
    float32 eigenvectors' leak of energy into the tail - measured on the 64 x 64 corduroy
    at eps 0.03, the TT error at fixed ranks was 2.3e-4 (relative) above the exact
    truncations' with float32 eigenvectors, 3e-8 with float64 ones. The Ritz values never
    exceed the true eigenvalues, so the predicted tail stays on the safe side.
    """
    lam, vec, partial = eig
    if gram64 is None:
        return eig
    s = gram64.shape[0]
    r, _ = select_rank(lam, norm2, allowance, max_rank)
    k = min(vec.shape[1], r + max(16, r // 4))
    if 2 * k > s:  # most of the space: the float64 eigh itself costs about as much
        lam64, vec64 = scipy.linalg.eigh(gram64, check_finite=False, driver="evd")
        return lam64[::-1], vec64[:, ::-1], False
    q = np.linalg.qr(gram64 @ vec[:, :k].astype(np.float64))[0]
    t = q.T @ (gram64 @ q)
    lam_k, w = scipy.linalg.eigh((t + t.T) * 0.5, check_finite=False)
    return lam_k[::-1], q @ w[:, ::-1], partial
