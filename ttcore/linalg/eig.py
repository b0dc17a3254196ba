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

from .operands import orthonormalize

__all__ = ["DEFLATED_ITERS", "DEFLATED_OVERSAMPLE", "DOMINANT_SHARE", "OVERSAMPLE",
           "PARTIAL_EIGH_MIN", "PARTIAL_K_MIN", "PARTIAL_MAX", "deflated_eigh",
           "deflated_full_eigh", "deflated_subspace", "dominant_pair", "eigh_desc", "full_eigh", "next_subspace",
           "probe", "refine", "select_rank", "subspace_eigh"]

#: Gram matrices at least this large get a randomized partial eigensolver first.
PARTIAL_EIGH_MIN = 1024
#: The smallest subspace the partial eigensolver starts with.
PARTIAL_K_MIN = 64
#: A subspace above ``1 / PARTIAL_MAX`` of the size costs about as much as the full ``eigh``.
PARTIAL_MAX = 4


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


def _orth(y: np.ndarray) -> np.ndarray:
    """Orthonormal basis of ``y``'s columns in ``y``'s dtype (numpy's qr works in float64)."""
    return scipy.linalg.qr(y, mode="economic", overwrite_a=True, check_finite=False)[0]


def _lu_basis(y: np.ndarray) -> np.ndarray:
    """A well-conditioned basis of ``y``'s columns: the (row-permuted) unit lower triangular
    factor of its LU decomposition with partial pivoting - the same range as a QR's, for a
    third of the work (2673 x 485 float32: 0.019 s against 0.066 s), between power steps
    where only the range matters."""
    return scipy.linalg.lu(y, permute_l=True, overwrite_a=True, check_finite=False)[0]


def _powered(gram: np.ndarray, k: int, iters: int, start: np.ndarray | None,
             orthonormal: bool = True) -> np.ndarray:
    """A basis of ``G^(iters+1) X`` in the Gram's dtype, renormalised after every product
    (LU, :func:`_lu_basis`; the last one a QR when ``orthonormal``); ``X`` Gaussian (fixed
    seed), its leading columns ``start`` (an earlier subspace) when given."""
    x = np.random.default_rng(0x5EED).standard_normal((gram.shape[0], k)).astype(gram.dtype)
    if start is not None:
        x[:, :start.shape[1]] = start
    q = x
    for i in range(iters + 1):
        y = gram @ q
        q = _orth(y) if orthonormal and i == iters else _lu_basis(y)
    return q


def probe(gram: np.ndarray, k: int, iters: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A cheap look at the leading spectrum: Ritz pairs of a ``k``-dimensional subspace after
    ``iters + 1`` products, Rayleigh-Ritz in the Gram's own dtype. The values (float64,
    descending) only size the subspace that :func:`subspace_eigh` then refines; the vectors
    (the Gram's dtype) start it."""
    q = _powered(gram, k, iters, None)
    t = q.T @ (gram @ q)
    lam, w = scipy.linalg.eigh((t + t.T) * 0.5, check_finite=False)
    return lam[::-1].astype(np.float64), q @ w[:, ::-1]


def subspace_eigh(gram: np.ndarray, k: int, iters: int = 2, gram64: np.ndarray | None = None,
                  start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Top-``k`` eigenpairs of a symmetric PSD matrix by randomized subspace iteration.

    ``iters + 1`` products in the Gram's dtype (from ``start``'s columns and Gaussian ones,
    fixed seed), then a Rayleigh-Ritz in float64: with ``gram64`` (the float64 Gram a float32
    ``gram`` was rounded from) after one more product with it - what :func:`refine` would
    add - else on ``gram`` upcast in row blocks. In float32 the Rayleigh-Ritz leaked 1.45 %
    more energy into the tail at the same rank than the exact eigenvectors (a 3648-wide Gram
    at rank 516, 64 x 64 corduroy; more power steps did not help), in float64 0.006 %. Ritz
    values never exceed the true eigenvalues, so a tail predicted from them errs on the safe
    side. The vectors are float64.
    """
    q = _powered(gram, k, iters, start, orthonormal=gram64 is None)
    if gram64 is not None:
        q = np.linalg.qr(gram64 @ q.astype(np.float64))[0]
        gq = gram64 @ q
    else:
        q = _orth(q.astype(np.float64))
        gq = np.empty_like(q)
        for a in range(0, gram.shape[0], 1024):
            gq[a:a + 1024] = gram[a:a + 1024].astype(np.float64) @ q
    t = q.T @ gq
    lam, w = scipy.linalg.eigh((t + t.T) * 0.5, check_finite=False)
    return lam[::-1], q @ w[:, ::-1]


def _extrapolated_rank(lam: np.ndarray, norm2: float, allowance: float, s: int) -> int | None:
    """The rank at which the Ritz values ``lam`` (descending), continued by a power law
    fitted to the values ``k/2 .. 3k/4`` (the converged ones), leave at most ``allowance``
    of ``norm2``; ``None`` with fewer than 4 of them to fit."""
    k = lam.size
    floor = 1e-300 * max(norm2, 1.0)
    need = norm2 - float(np.sum(lam)) - allowance
    lo, hi = k // 2, (3 * k) // 4
    if hi - lo < 4 or lam[hi - 1] <= floor:
        return None
    if need <= 0:
        return k
    i = np.arange(lo, hi) + 1.0
    p = -np.polyfit(np.log(i), np.log(np.maximum(lam[lo:hi], floor)), 1)[0]
    j = np.arange(k + 1, s + 1, dtype=np.float64)
    cum = np.cumsum(lam[hi - 1] * (j / hi) ** -max(p, 0.0))
    fits = np.flatnonzero(cum >= need)
    return k + 1 + int(fits[0]) if fits.size else s


def next_subspace(lam: np.ndarray, norm2: float, allowance: float, s: int) -> int:
    """The next subspace size after ``k = lam.size`` Ritz values could not hold the rank.

    The energy left beyond the subspace (``norm2`` minus the Ritz values, minus the
    allowance) must be covered by the eigenvalues after ``k``. Each is at most the last Ritz
    value (a lower bound on how many are needed); the power-law extrapolation of
    :func:`_extrapolated_rank` gives an estimate, taken with 10 % to spare (with fewer than 4
    values to fit: ``2 k``). Doubling instead (the earlier rule) overshot: the 64 x 64
    corduroy's second right-to-left step (a 3078-wide Gram at rank 448) ran at ``k = 768``
    after 384, 2.1 s against 1.4 s at 576. At least ``1.25 k``.
    """
    k = lam.size
    lam = np.clip(lam.astype(np.float64), 0.0, None)
    need = norm2 - float(np.sum(lam)) - allowance
    more = need / max(float(lam[-1]), 1e-300 * max(norm2, 1.0))  # at least this many more
    least = max(int(math.ceil(1.25 * k)), int(math.ceil((k + max(0.0, more)) / 0.8)))
    est = _extrapolated_rank(lam, norm2, allowance, s)
    if est is None:
        return max(2 * k, least)
    return max(least, int(math.ceil(1.1 * est / 0.8)))


#: The subspace refined by :func:`subspace_eigh` is this many times the rank the probe
#: predicts. On the 64 x 64 corduroy's 2673-wide Gram at rank 317 (eps 0.03, right to left),
#: the energy the exact eigenvectors keep minus the subspace's, as a fraction of the trace,
#: started from the probe (2 products) with 2 more and the float64 one: 3.9e-8 at 1.3 r,
#: 8.7e-9 at 1.45 r (1.1 s with the probe; the earlier two subspaces and refine: 7.9e-9 in
#: 1.8 s); without the probe's start, 3 products: 1.1e-7 at 1.25 r, 7e-9 at 1.45 r.
OVERSAMPLE = 1.45


#: An eigenvalue holding at least this share of the trace is deflated before float32 work.
DOMINANT_SHARE = 0.5
#: The deflated subspace (:func:`deflated_eigh`) is this many times the rank the probe predicts,
#: after :data:`DEFLATED_ITERS` + 1 float32 products. On the 64 x 64 corduroy's 2754-wide
#: Gram at rank 333 (the top eigenvalue 94.5 % of the trace), the energy the exact
#: eigenvectors keep minus the subspace's, as a fraction of the trace: 1.4e-8 at 1.3 r after
#: 4 products (0.90 s with the probe; :func:`subspace_eigh`'s 1.45 r, 2 float32 products and
#: the float64 ones: 2.1e-8 in 1.05 s), 7.1e-8 after 3, 4.4e-8 at 1.2 r after 4.
DEFLATED_OVERSAMPLE = 1.3
DEFLATED_ITERS = 3


def dominant_pair(gram64: np.ndarray, tol: float = 1e-6, max_iter: int = 16
                  ) -> tuple[float, np.ndarray] | None:
    """The top eigenpair of a symmetric PSD float64 matrix if it holds at least
    :data:`DOMINANT_SHARE` of the trace, by power iteration (fixed seed), else ``None``.

    Converged when ``||G u - lam u|| <= tol * (trace - lam)``: relative to what the deflated
    Gram keeps, since an error ``d`` in ``u`` leaves ``lam * d`` of coupling in it (a
    tolerance relative to ``lam`` left a coupling as large as the second eigenvalue). The
    Rayleigh quotient never exceeds the top eigenvalue, so once it reaches the share the
    eigenvalue does too; if it has not after 3 products, or the residual has not converged
    after ``max_iter`` (a second eigenvalue nearly as large, or a remainder below float64
    resolution), the answer is ``None`` - a bounded number of products either way.
    """
    trace = float(np.trace(gram64))
    if not trace > 0.0:
        return None
    u = np.random.default_rng(0x5EED).standard_normal(gram64.shape[0])
    u /= np.linalg.norm(u)
    for i in range(max_iter):
        w = gram64 @ u
        lam = float(u @ w)
        if lam < DOMINANT_SHARE * trace:
            if i >= 2:
                return None
        elif np.linalg.norm(w - lam * u) <= tol * max(trace - lam, 1e-8 * lam):
            return lam, u
        u = w / np.linalg.norm(w)
    return None


def _deflated(gram64: np.ndarray, lam: float, u: np.ndarray) -> np.ndarray:
    """``G - lam u u^T`` rounded to float32 (computed in float64 in row bands, so the
    rounding is relative to what is left, not to ``lam``)."""
    s = gram64.shape[0]
    out = np.empty((s, s), dtype=np.float32)
    for a in range(0, s, 256):
        out[a:a + 256] = gram64[a:a + 256] - np.outer(lam * u[a:a + 256], u)
    return out


def deflated_subspace(work: np.ndarray, lam1: float, u1: np.ndarray, k: int, iters: int,
                      start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Top ``k + 1`` eigenpairs of ``G = work + lam1 u1 u1^T`` (``work`` float32, the
    deflated Gram of :func:`_deflated`; ``u1`` a unit float64 vector).

    ``iters + 1`` float32 products with ``work`` (from ``start``'s columns and Gaussian
    ones, fixed seed), the basis made orthonormal to ``u1`` in float64, and a Rayleigh-Ritz
    of ``G`` on ``[u1, basis]``: its float32 product is with ``work`` only, whose rounding is
    relative to the second eigenvalue, and ``lam1`` enters exactly. Ritz values never exceed
    the true eigenvalues. The vectors are float64, values descending.
    """
    q = _powered(work, k, iters, start)
    z = q.astype(np.float64)
    z -= np.outer(u1, u1 @ z)
    z = orthonormalize(z)
    basis = np.concatenate([u1[:, None], z], axis=1)
    t = basis.T @ (work @ basis.astype(np.float32)).astype(np.float64)
    t[0, 0] += lam1
    lam, w = scipy.linalg.eigh((t + t.T) * 0.5, check_finite=False)
    return lam[::-1], basis @ w[:, ::-1]


def deflated_eigh(gram64: np.ndarray, top: tuple[float, np.ndarray], norm2: float,
                  allowance: float, max_rank: int | None
                  ) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """:func:`eigh_desc`'s partial path for a Gram whose top eigenpair ``top`` dominates
    (:func:`dominant_pair`): the same probe and subspace sizing, all products in float32 on
    the deflated Gram (:func:`deflated_subspace`) instead of float32 ones on ``G`` and
    float64 ones to refine. ``None`` when the rank needs more than ``1 / PARTIAL_MAX`` of
    the size (the caller's full ``eigh``)."""
    s = gram64.shape[0]
    lam1, u1 = top
    work = _deflated(gram64, lam1, u1)
    k = max(PARTIAL_K_MIN, s // 8)
    lam, start = probe(work, k, iters=1)
    lam = np.concatenate(([lam1], lam))
    r, _ = select_rank(lam, norm2, allowance, max_rank)
    if r > 0.8 * lam.size:
        est = _extrapolated_rank(lam, norm2, allowance, s)
        r = min(max(r, est or int(math.ceil(1.25 * lam.size))), max_rank or s)
    k = max(PARTIAL_K_MIN, int(math.ceil(DEFLATED_OVERSAMPLE * r)))
    while PARTIAL_MAX * k <= s:
        lam, vec = deflated_subspace(work, lam1, u1, k - 1, DEFLATED_ITERS, start[:, :k - 1])
        r, _ = select_rank(lam, norm2, allowance, max_rank)
        if r <= 0.8 * k:
            return lam, vec, True
        start = vec[:, 1:]  # the leading Ritz vector is u1's, which the products annihilate
        k = max(int(math.ceil(DEFLATED_OVERSAMPLE * r)), next_subspace(lam, norm2, allowance, s))
    return None


def eigh_desc(gram: np.ndarray, norm2: float, allowance: float, max_rank: int | None,
              full: bool = False, gram64: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Eigenpairs of the Gram matrix in descending order, possibly only the leading ones.

    For large matrices whose needed rank is a small part of the size, a randomized subspace
    iteration (a few GEMMs) replaces the full ``eigh`` (whose tridiagonalisation is slow,
    memory-bound BLAS-2). A cheap probe (:func:`probe`, ``s / 8`` vectors, Rayleigh-Ritz in
    the Gram's dtype) predicts the rank - from its Ritz values, or extrapolated from their
    decay when they cannot hold it (:func:`_extrapolated_rank`) - and one subspace of
    :data:`OVERSAMPLE` times that rank, started from the probe's vectors, is refined
    (:func:`subspace_eigh`, in float64 on ``gram64`` when given). It must hold its rank with
    20% to spare, else a larger one follows (:func:`next_subspace`). A subspace above ``s /
    4`` costs about as much as the full ``eigh`` (measured at ``s = 2349``: 16 s for ``k = s
    / 2`` and for the full ``eigh``, 4-6 s for ``s / 8`` and ``s / 4``), so such a rank goes
    to the full ``eigh`` at once. The probe replaced a first float64-refined subspace of
    ``s / 8`` that the corduroy's rank outgrew (1.8 s for that step's eigenpairs, now 1 s).
    With ``gram64`` the pairs are refined on it (:func:`refine` for the full ``eigh``).
    A float32 Gram whose float64 one has a dominant eigenvalue (:func:`dominant_pair`: the
    mean of nonnegative data, 94.5 % of the trace on the corduroy) takes the deflated path
    instead (:func:`deflated_eigh`): float32 products on ``G - lam1 u1 u1^T`` resolve the
    tail as well as the float64 refinement did on ``G``, at half the cost of its products.
    Returns ``(lam, vec, partial)``.
    """
    s = gram.shape[0]
    top = None
    if not full and s >= PARTIAL_EIGH_MIN:
        top = (dominant_pair(gram64) if gram64 is not None and gram.dtype == np.float32
               else None)
        if top is not None:
            assert gram64 is not None
            got = deflated_eigh(gram64, top, norm2, allowance, max_rank)
            if got is not None:
                return got
    if not full and s >= PARTIAL_EIGH_MIN and top is None:
        k = max(PARTIAL_K_MIN, s // 8)
        lam, vec = probe(gram, k, iters=1)
        r, _ = select_rank(lam, norm2, allowance, max_rank)
        if r > 0.8 * k:  # the probe cannot hold it: extrapolate the decay of its Ritz values
            est = _extrapolated_rank(lam, norm2, allowance, s)
            r = min(max(r, est or int(math.ceil(1.25 * k))), max_rank or s)
        k = max(PARTIAL_K_MIN, int(math.ceil(OVERSAMPLE * r)))
        while PARTIAL_MAX * k <= s:
            lam, vec = subspace_eigh(gram, k, iters=1, gram64=gram64, start=vec[:, :k])
            r, _ = select_rank(lam, norm2, allowance, max_rank)
            if r <= 0.8 * k:
                return lam, vec, True
            k = max(int(math.ceil(OVERSAMPLE * r)), next_subspace(lam, norm2, allowance, s))
    if gram64 is not None and gram.dtype == np.float32:
        if top is None and s < PARTIAL_EIGH_MIN:
            top = dominant_pair(gram64)
        if top is not None:
            eig = deflated_full_eigh(gram64, top, norm2, allowance, max_rank)
            return refine(gram64, eig, norm2, allowance, max_rank)
    eig = full_eigh(gram, overwrite=not full)
    return eig if gram64 is None else refine(gram64, eig, norm2, allowance, max_rank)


def deflated_full_eigh(gram64: np.ndarray, top: tuple[float, np.ndarray], norm2: float,
                       allowance: float, max_rank: int | None
                       ) -> tuple[np.ndarray, np.ndarray, bool]:
    """The float32 ``eigh`` for :func:`refine`, of the Gram deflated by its dominant pair
    ``top``: all eigenvalues (``lam1`` in place of the deflated direction's), and the
    leading vectors :func:`refine` takes (``u1`` first; float32).

    The float32 eigenvectors of ``G`` itself are accurate relative to the top eigenvalue
    only, so a dominant one leaves the tail's poorly resolved and one float64 refinement
    step short of the exact truncation: on the 64 x 64 corduroy's third right-to-left step
    (999 wide, rank 214, the top eigenvalue most of the trace) the TT error was 2.4e-5
    (relative) above the exact float64 eigenvectors' at steps 2 and 3, 0.5e-5 with both
    deflated.
    """
    s = gram64.shape[0]
    lam1, u1 = top
    lam_d, vec_d, _ = full_eigh(_deflated(gram64, lam1, u1), overwrite=True)
    j = int(np.argmax(np.abs(u1.astype(vec_d.dtype) @ vec_d)))  # the deflated direction
    lam = np.concatenate(([lam1], np.delete(lam_d, j)))
    r, _ = select_rank(lam, norm2, allowance, max_rank)
    k = min(s, r + max(16, r // 4))
    vec = np.empty((s, k), dtype=vec_d.dtype)
    vec[:, 0] = u1
    others = [c for c in range(min(s, k + 1)) if c != j][:k - 1]
    vec[:, 1:] = vec_d[:, others]
    return lam, vec, False


def full_eigh(gram: np.ndarray, overwrite: bool = False
              ) -> tuple[np.ndarray, np.ndarray, bool]:
    """All eigenpairs (LAPACK ``syevd``) in descending order, as :func:`eigh_desc` returns
    them; ``overwrite`` lets LAPACK use ``gram`` as workspace."""
    lam, vec = scipy.linalg.eigh(gram, overwrite_a=overwrite, check_finite=False, driver="evd")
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
