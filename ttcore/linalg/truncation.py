"""The truncation ladder: the smallest rank whose *measured* discarded energy fits a budget.

One function, :func:`truncate`, for either side of a matrix ``M`` (``m x n``, short side
``s``): ``side="left"`` gives ``M ~ U C`` with ``U`` (``m x r``) orthonormal (a left-to-right
TT-SVD step, a rounding step, a PCA), ``side="right"`` gives ``M ~ C V^T`` with ``V``
(``n x r``) orthonormal (a right-to-left TT-SVD step). The budget is ``rel * ||M||^2``.

How (see :func:`truncate`): a Gram matrix of the short side (one ``syrk`` pass) and its
eigenvectors - a full ``eigh`` for small ``s``, a randomized subspace iteration when
``s >= 1024`` and the needed rank is a small part of ``s`` - in float32 when the budget is at
least ``1e-4`` of ``||M||^2``, in float64 below that; an exact float64 SVD when even a
float64 Gram could not resolve the tail (``< 1e-11``); an adaptive randomized range finder
when ``s`` is too large for a Gram matrix (``s > 8192``). Whatever picked the basis, the
discarded energy is measured (``||M||^2 - ||U^T M||^2`` with ``U`` re-orthonormalised in
float64, or the residual itself where float32 would cancel), and the rank grows until it fits
- the rank-growing ladder (:func:`_ladder`) is shared by both sides - so the guarantee never
rests on estimated eigenvalues. LAPACK failures fall back to the exact SVD.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import scipy.linalg

from .._validate import InsufficientMemoryError, check_memory
from ..progress import ProgressCallback, report
from . import norms, operands
from .eig import eigh_desc, select_rank
from .norms import sq_norm
from .randomized import GramCheaper, range_finder
from .truncated import Truncation
from .operands import (
    Matrix,
    Rows,
    Transposed,
    byte_gram_add,
    compact_columns,
    is_bytes,
    orthonormalize,
    residual_energy,
    symmetrize_upper,
    syrk_add,
)

__all__ = ["Side", "Truncation", "truncate"]

log = logging.getLogger(__name__)

Side = Literal["left", "right"]

#: Float32 Gram + eigh is used when a step's error budget is at least this
#: fraction of the unfolding's energy (float32 rounding of the measured energy
#: is then below 1e-3 of the budget); below, float64 Gram.
_GRAM32_MIN_BUDGET = 1e-4
#: Below this fraction even a float64 Gram cannot resolve the tail: exact SVD.
_GRAM64_MIN_BUDGET = 1e-11
#: Short sides above this use the randomized range finder instead of a Gram matrix.
_GRAM_MAX = 8192


def truncate(op: Any, norm2: float | None, rel: float, max_rank: int | None, dtype: np.dtype,
             progress: ProgressCallback | None, label: str, *, side: Side = "left",
             keep_c: bool = True, last: bool = False, fixed_rank: bool = False) -> Truncation:
    """Truncate ``op`` to the smallest rank whose measured discarded energy is within
    ``rel * ||op||^2`` (or to ``max_rank``).

    Parameters
    ----------
    op
        ``side="left"``: a :class:`~ttcore.linalg.operands.Matrix`; ``"right"``: a
        :class:`~ttcore.linalg.operands.Rows`.
    norm2
        ``||M||^2`` if known (float64), else measured during the first pass.
    rel
        The budget as a fraction of ``||M||^2``.
    max_rank
        Optional rank cap (``capped`` is set when it binds and the budget is missed).
    dtype
        Dtype of the returned factors (float32 or float64).
    progress, label
        Progress callback (may cancel) and the step's name for messages.
    side
        Which factor is orthonormal (see the module notes).
    keep_c
        Right side only: ``False`` keeps only ``V`` (the caller recomputes ``M V`` on the fly);
        the kept energy is then ``trace(V^T G V)`` of the float64 Gram.
    last
        Right side only: the last right-to-left step needs no orthonormal right factor, so a
        wide ``M`` returns the left factorisation's ``U`` and ``C`` as they are.
    fixed_rank
        Left side only: exactly ``max_rank`` components (or the full rank if smaller), with
        ``rel`` 0: the Gram runs in ``dtype`` (no tail has to be resolved) and the discarded
        energy is still measured.
    """
    if fixed_rank and (max_rank is None or side != "left"):
        raise ValueError("fixed_rank truncates the left side to a given max_rank")
    try:
        if side == "left":
            return _left(op, norm2, rel, max_rank, dtype, progress, label, fixed_rank)
        return _right(op, norm2, rel, max_rank, dtype, progress, label, keep_c, last)
    except np.linalg.LinAlgError as exc:
        log.warning("%s: %s; retrying with an exact SVD", label, exc)
        tr = _svd(op, rel, max_rank, dtype, progress, label, side)
        tr.method += "-fallback"
        return tr


# ---- the shared ladder ---------------------------------------------------------------------


def _gram_dtype(dtype: np.dtype, rel: float, float32_ok: bool = True) -> np.dtype | None:
    """The Gram's dtype for a budget of ``rel`` (``None``: only an exact SVD resolves it)."""
    if dtype == np.float32 and rel >= _GRAM32_MIN_BUDGET and float32_ok:
        return np.dtype(np.float32)
    if rel >= _GRAM64_MIN_BUDGET:
        return np.dtype(np.float64)
    return None


def _gram(blocks: Any, s: int, acc: Any, transpose: bool, total: int, norm2: float | None,
          progress: ProgressCallback | None, label: str, exact: bool = False
          ) -> tuple[np.ndarray, float]:
    """The ``s x s`` Gram of the short side, summed block by block with ``syrk``, and
    ``||M||^2`` (measured in the same pass when not given).

    ``exact``: the blocks are float32 holding 1-byte integers and ``acc`` is float64; the
    Gram is summed exactly (:func:`~ttcore.linalg.operands.byte_gram_add`) and ``||M||^2``
    is its trace."""
    gram = np.zeros((s, s), dtype=acc)
    measured = 0.0
    add = byte_gram_add if exact else syrk_add
    for _, b, blk in blocks:
        add(gram, blk.T if transpose else blk)
        if norm2 is None and not exact:
            measured += sq_norm(blk)
        report(progress, 0.6 * b / total, f"{label}: Gram matrix")
    symmetrize_upper(gram)
    if exact and norm2 is None:
        measured = float(np.trace(gram))
    return gram, measured if norm2 is None else norm2


def _ladder(gram: np.ndarray, eig: tuple[np.ndarray, np.ndarray, bool], s: int, norm2: float,
            allowance: float, max_rank: int | None, label: str,
            project: Callable[[np.ndarray, int], tuple[Any, np.ndarray]],
            trim: Callable[[Any, int], Any],
            settle: Callable[[Any, int, float], tuple[Any, float]],
            start: Callable[[int], None] | None = None,
            ) -> tuple[Any, int, float, bool, bool]:
    """Grow the rank from the eigenvalues' estimate until the measured tail fits.

    ``project(vec, r)`` builds the rank-``r`` factorisation from the leading eigenvectors and
    returns it with the energy it keeps per basis vector (measured, float64); ``trim(state,
    r)`` cuts it to a smaller rank; ``settle(state, r, kept)`` finishes a rung (casts, a
    residual measured where float32 cancels) and returns the kept energy to judge;
    ``start(r)`` is told the first rank. Returns ``(state, r, kept, capped, partial)``.
    """
    lam, vec, partial = eig
    r, capped = select_rank(lam, norm2, allowance, max_rank)
    if not capped:  # a small margin over the eigenvalue estimate; measured energies trim it
        r = min(vec.shape[1], r + max(1, r // 50), max_rank or s)
    if start is not None:
        start(r)
    state: Any = None
    failed = 0  # the largest rank whose settled tail was measured over the budget
    while True:
        state = None  # free a previous attempt before the next one is built
        state, energies = project(vec, r)
        cum = np.cumsum(energies)
        kept = float(cum[-1])
        if not capped:
            # drop trailing basis vectors the measured energies show are not needed - never
            # down to a rank already measured too small (float32 projections and residuals
            # can disagree near the budget: trimming back to it looped forever)
            fits = np.flatnonzero(norm2 - cum <= allowance)
            if fits.size and max(fits[0] + 1, failed + 1) < r:
                r = max(int(fits[0]) + 1, failed + 1)
                state, kept = trim(state, r), float(cum[r - 1])
        state, kept = settle(state, r, kept)
        discarded = max(0.0, norm2 - kept)
        if discarded <= allowance or capped or r >= s:
            return state, r, kept, capped and discarded > allowance, partial
        # the eigenvalues were too optimistic (rounding): grow the rank and measure again
        failed = r
        new_r = min(s, r + max(1, r // 20))
        if max_rank is not None and new_r > max_rank:
            new_r, capped = max_rank, True
            if new_r == r:
                return state, r, kept, discarded > allowance, partial
        log.debug("%s: measured tail %.3g > budget %.3g at rank %d; trying %d", label,
                  discarded, allowance, r, new_r)
        if new_r > vec.shape[1]:  # the partial eigenbasis is exhausted: complete it
            lam, vec, partial = eigh_desc(gram, norm2, allowance, max_rank, full=True)
        r = new_r


def _method(gdtype: np.dtype, partial: bool) -> str:
    return ("gram32" if gdtype == np.float32 else "gram64") + ("r" if partial else "")


# ---- M ~ U C ---------------------------------------------------------------------------


def _fits(nbytes: int) -> bool:
    """Whether :func:`check_memory` would let a job of ``nbytes`` run."""
    try:
        check_memory(int(nbytes), "a Gram")
    except InsufficientMemoryError:
        return False
    return True


def _left_work(shape: tuple[int, int], gdtype: np.dtype, dtype: np.dtype,
               max_rank: int | None) -> int:
    """Bytes of :func:`_left`'s Gram path: the Gram (float64 accumulation when small),
    eigh copy + vectors + workspace, the blocks, the output (at most ``M``)."""
    m, n = shape
    s, isz = min(m, n), gdtype.itemsize
    return (s * s * (8 + 4 * isz) + s * min(s, n if m <= n else m) * isz
            + 2 * operands.block_elems(m * n) * isz + min(s, max_rank or s) * max(m, n)
            * dtype.itemsize)


def _left(mat: Matrix, norm2: float | None, rel: float, max_rank: int | None, dtype: np.dtype,
          progress: ProgressCallback | None, label: str, fixed_rank: bool = False
          ) -> Truncation:
    """``M ~ U C`` by the Gram of the short side (see the module notes)."""
    m, n = mat.shape
    s = min(m, n)
    gdtype = np.dtype(dtype) if fixed_rank else _gram_dtype(dtype, rel)
    if gdtype is None:
        return _svd(mat, rel, max_rank, dtype, progress, label, "left")
    if s > _GRAM_MAX:
        try:
            return range_finder(mat, norm2, rel, max_rank, dtype, gdtype, progress, label,
                                gram_fallback=lambda: _fits(_left_work(mat.shape, gdtype,
                                                                       dtype, max_rank)))
        except GramCheaper:
            pass
    check_memory(_left_work(mat.shape, gdtype, dtype, max_rank), f"{label} (Gram {s} x {s})")
    wide = m <= n
    acc = np.float64 if s * s * 8 <= (64 << 20) else gdtype
    gram, norm2 = _gram(mat.col_blocks(gdtype) if wide else mat.row_blocks(gdtype), s, acc,
                        not wide, n if wide else m, norm2, progress, label)
    allowance = rel * norm2
    acc64 = gram if gram.dtype != gdtype else None
    gram = gram.astype(gdtype, copy=False)
    report(progress, 0.6, f"{label}: eigendecomposition ({s} x {s})")
    eig = eigh_desc(gram, norm2, allowance, max_rank, gram64=acc64)
    if acc64 is not None:  # the eigh may have overwritten the float32 Gram: complete from this
        gram = acc64
    del acc64

    def project(vec: np.ndarray, r: int) -> tuple[Any, np.ndarray]:
        # project in the Gram's precision; measure the energy of every row of C = U^T M
        # (exact per basis vector because U is orthonormal) before the cast to ``dtype``
        row_e = np.zeros(r)
        if wide:
            u = vec[:, :r]
            if gdtype == np.float32:
                u = orthonormalize(u)
            u = np.ascontiguousarray(u, dtype=gdtype)
            c = np.empty((r, n), dtype=dtype)
            for a, b, blk in mat.col_blocks(gdtype):
                part = u.T @ blk
                row_e += np.einsum("ij,ij->i", part, part, dtype=np.float64)
                c[:, a:b] = part
                report(progress, 0.8 + 0.2 * b / n, f"{label}: projecting onto rank {r}")
            return (u, c), row_e
        v = np.ascontiguousarray(vec[:, :r], dtype=gdtype)
        w = np.empty((m, r), dtype=gdtype)
        for a, b, blk in mat.row_blocks(gdtype):
            w[a:b] = blk @ v
        q = np.linalg.qr(w)[0]
        u = np.ascontiguousarray(q if gdtype == np.float64 else orthonormalize(q))
        c_acc = np.zeros((r, n), dtype=gdtype)
        for a, b, blk in mat.row_blocks(gdtype):
            c_acc += u[a:b].T @ blk
        row_e = np.einsum("ij,ij->i", c_acc, c_acc, dtype=np.float64)
        return (u, c_acc.astype(dtype, copy=False)), row_e

    def trim(state: Any, r: int) -> Any:
        u, c = state
        return u[:, :r], c[:r]

    def settle(state: Any, r: int, kept: float) -> tuple[Any, float]:
        u, c = state
        u = np.ascontiguousarray(u, dtype=dtype)
        if r >= s:  # a complete orthonormal basis discards nothing (no float32 noise floor)
            kept = norm2
        elif gdtype == np.float32:
            # ||M||^2 - ||C||^2 cancels, and float32 leaves an uncertainty of up to a few
            # per cent of a small budget: measure ||M - U C||^2 itself (one more pass)
            resid = residual_energy(mat, u, c, gdtype, wide)
            if resid is not None:
                kept = norm2 - resid
        return (u, c), kept

    (u, c), r, kept, capped, partial = _ladder(
        gram, eig, s, norm2, allowance, max_rank, label, project, trim, settle,
        start=lambda r: report(progress, 0.8, f"{label}: projecting onto rank {r}"))
    del gram
    same = gdtype == dtype and r < s  # C as computed: its norm is the kept energy
    return Truncation(u, c, norm2, kept, capped, _method(gdtype, partial),
                      kept if same else sq_norm(c))


# ---- M ~ C V^T -------------------------------------------------------------------------


def _right_work(shape: tuple[int, int], gdtype: np.dtype, dtype: np.dtype,
                max_rank: int | None, keep_c: bool) -> int:
    """Bytes of :func:`_right`'s Gram path: the Gram as summed (float64 unless a kept ``C``
    sums it in the compute dtype, plus a float64 copy when small), the eigensolver's vectors
    and workspace (``3 s^2`` values), the float64 ``V``, the blocks and a kept ``C`` (in the
    narrower of the two dtypes, once more when cast up to ``dtype``, and the buffer that
    measures its norm), each at the largest rank possible."""
    m, n = shape
    s, isz = min(m, n), gdtype.itemsize
    r = min(s, max_rank or s)
    acc = isz if keep_c else 8
    work = s * s * (acc + 3 * isz) + 8 * s * r + 2 * operands.block_elems(m * n) * isz
    if keep_c and s * s * 8 <= (64 << 20):
        work += s * s * 8
    if keep_c:
        stored = min(isz, dtype.itemsize)
        work += m * r * (stored + (dtype.itemsize if dtype.itemsize > stored else 0))
        work += 8 * min(m * r, norms.CHUNK)
    return work


def _right(op: Rows, norm2: float | None, rel: float, max_rank: int | None, dtype: np.dtype,
           progress: ProgressCallback | None, label: str, keep_c: bool,
           last: bool) -> Truncation:
    """``M ~ C V^T``: Gram of the columns for a tall ``M`` (the usual case of a right-to-left
    sweep); a wide ``M`` goes through the left truncation and a QR of ``C^T``; too large a
    short side, through the randomized range finder on ``M^T`` - or the Gram after all once
    the range finder finds the rank near full."""
    m, n = op.shape
    s = min(m, n)
    gdtype = _gram_dtype(dtype, rel, float32_ok=keep_c)
    if gdtype is None:
        return _svd(op, rel, max_rank, dtype, progress, label, "right")
    if n > m:
        return _right_by_left(op, norm2, rel, max_rank, dtype, progress, label, last)
    if s > _GRAM_MAX:
        if norm2 is None:
            norm2 = sum(sq_norm(b) for _, _, b in op.row_blocks(gdtype))
        try:
            tr = range_finder(Transposed(op), norm2, rel, max_rank, dtype, gdtype, progress,
                              label, gram_fallback=lambda: _fits(_right_work(
                                  op.shape, gdtype, dtype, max_rank, keep_c)))
            return Truncation(tr.basis, np.ascontiguousarray(tr.coef.T), tr.norm2, tr.kept,
                              tr.capped, tr.method, sq_norm(tr.coef))
        except GramCheaper:
            pass
    # a kept C is measured on its own, so the Gram only proposes V: summed in the compute dtype
    # in place (float32: syrk_add's in-place ssyrk), upcast afterwards for the float64 step of
    # the eigensolver when small enough (error at the corduroy's ranks unchanged, +2.7e-6
    # relative to the exact truncations' against +2.4e-6 with a float64 sum)
    acc = np.float64 if not keep_c else gdtype
    check_memory(_right_work(op.shape, gdtype, dtype, max_rank, keep_c),
                 f"{label} (Gram {s} x {s})")
    # the first step of a uint8 input keeps only V, judged on the float64 Gram: summed exactly
    exact = not keep_c and op.right is None and is_bytes(op.tensor.dtype)
    gram, norm2 = _gram(op.row_blocks(np.dtype(np.float32) if exact else gdtype), s, acc, True,
                        m, norm2, progress, label, exact=exact)
    allowance = rel * norm2
    gram64 = gram if not keep_c else None
    acc64 = gram if gram.dtype != gdtype else None
    if acc64 is None and gram.dtype == np.float32 and s * s * 8 <= (64 << 20):
        acc64 = gram.astype(np.float64)
    gram = gram.astype(gdtype, copy=False)
    report(progress, 0.6, f"{label}: eigendecomposition ({s} x {s})")
    eig = eigh_desc(gram if gram64 is None else gram.copy(), norm2, allowance, max_rank,
                    gram64=acc64)
    if acc64 is not None:  # the eigh may have overwritten the float32 Gram: complete from this
        gram = acc64
    del acc64

    def project(vec: np.ndarray, r: int) -> tuple[Any, np.ndarray]:
        v = orthonormalize(np.ascontiguousarray(vec[:, :r], dtype=np.float64))
        if gram64 is not None:  # energy of every column of M V from the float64 Gram
            return (v, None), np.einsum("ij,ij->j", v, gram64 @ v)
        report(progress, 0.8, f"{label}: projecting onto rank {r}")
        vg = v.astype(gdtype)
        # C is stored as it is returned (a float64 C of a float32 job was cast afterwards:
        # one float64 and one float32 copy at once, 11 GB at the full-size step 3 of eps
        # 0.0155); its column energies come from the products before rounding
        c = np.empty((m, r), dtype=dtype if dtype.itemsize < gdtype.itemsize else gdtype)
        col_e = np.zeros(r)
        for a, b, blk in op.row_blocks(gdtype):
            part = blk @ vg
            col_e += np.einsum("ij,ij->j", part, part, dtype=np.float64)
            c[a:b] = part
            report(progress, 0.8 + 0.2 * b / m, f"{label}: projecting onto rank {r}")
        return (v, c), col_e

    def trim(state: Any, r: int) -> Any:
        v, c = state
        return v[:, :r], None if c is None else compact_columns(c, r)

    def settle(state: Any, r: int, kept: float) -> tuple[Any, float]:
        v, c = state
        if r >= s:
            return state, norm2
        if gdtype == np.float32 and c is not None and op.right is None:
            # as on the left: ||M||^2 - ||C||^2 cancels in float32 (a constant's last step
            # reported 2.5e-4 for a true 1.3e-7), so measure ||M - C V^T||^2 itself - one
            # more pass over an operator held in memory (a lazy A V would re-read the input)
            vt = np.ascontiguousarray(v.T, dtype=gdtype)
            resid = sum(sq_norm(blk - c[a:b] @ vt) for a, b, blk in op.row_blocks(gdtype))
            return state, norm2 - resid
        return state, kept

    (v, c), r, kept, capped, partial = _ladder(gram, eig, s, norm2, allowance, max_rank,
                                               label, project, trim, settle)
    del gram
    if c is None:
        c_out, c_norm2 = np.empty((0, r), dtype=dtype), kept
    else:
        c_out = c.astype(dtype, copy=False)
        c_norm2 = kept if c.dtype == gdtype and c_out is c else sq_norm(c_out)
    return Truncation(np.ascontiguousarray(v, dtype=dtype), c_out, norm2, kept, capped,
                      _method(gdtype, partial), c_norm2)


def _right_by_left(op: Rows, norm2: float | None, rel: float, max_rank: int | None,
                   dtype: np.dtype, progress: ProgressCallback | None, label: str,
                   last: bool) -> Truncation:
    """A right truncation of a wide ``M``: ``M ~ U B``, ``B^T = Q R``, so
    ``M ~ (U R^T) Q^T``."""
    tr = truncate(Matrix(op.dense(dtype)), norm2, rel, max_rank, dtype, progress, label)
    if last:  # the last step needs no orthonormal right factor: cores U and B
        return Truncation(tr.coef.T, tr.basis, tr.norm2, tr.kept, tr.capped, tr.method,
                          tr.c_norm2)
    q, rr = np.linalg.qr(tr.coef.T.astype(np.float64))
    c = (tr.basis.astype(np.float64) @ rr.T).astype(dtype)
    return Truncation(q.astype(dtype), c, tr.norm2, tr.kept, tr.capped, tr.method,
                      sq_norm(c))


# ---- exact SVD -----------------------------------------------------------------------------


def _svd(op: Any, rel: float, max_rank: int | None, dtype: np.dtype,
         progress: ProgressCallback | None, label: str, side: Side) -> Truncation:
    """Exact float64 SVD truncation (tight tolerances, where a Gram would lose the tail; the
    fallback after a LAPACK failure)."""
    a, u, sv, vt = _dense_svd(op, progress, label)
    norm2 = sq_norm(a)
    allowance = rel * norm2
    r, capped = select_rank(sv ** 2, norm2, allowance, max_rank)
    if side == "left":
        basis = np.ascontiguousarray(u[:, :r])
        coef = (basis.T @ a).astype(dtype)
    else:
        basis = np.ascontiguousarray(vt[:r].T)
        coef = (a @ basis).astype(dtype)
    # the tail of the singular values is the discarded energy without cancellation
    tail = float(np.sum(sv[r:].astype(np.float64) ** 2))
    return Truncation(basis.astype(dtype), coef, norm2, max(0.0, norm2 - tail),
                      capped and tail > allowance, "svd64", sq_norm(coef))


def _dense_svd(mat: Any, progress: ProgressCallback | None, label: str
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, U, s, V^T)``: ``mat`` (``.shape``, ``.dense(dtype)``) as float64 and its SVD.

    The memory is checked first; gesdd can fail to converge, gesvd is slower but robust.
    """
    m, n = mat.shape
    k = min(m, n)
    check_memory(8 * (m * n * 2 + k * (m + n) + k * k), f"{label} (exact SVD {m} x {n})")
    report(progress, 0.1, f"{label}: exact SVD ({m} x {n})")
    a = mat.dense(np.dtype(np.float64))
    try:
        u, sv, vt = scipy.linalg.svd(a, full_matrices=False, check_finite=False,
                                     lapack_driver="gesdd")
    except np.linalg.LinAlgError:
        u, sv, vt = scipy.linalg.svd(a, full_matrices=False, check_finite=False,
                                     lapack_driver="gesvd")
    return a, u, sv, vt
