"""TT-SVD: a dense tensor into a tensor train with a guaranteed relative error.

Algorithm notes (see :func:`tt_svd`):

- Each TT-SVD step truncates one unfolding ``M`` (``m x n``, short side ``s``)
  with the truncation ladder of :mod:`ttcore.linalg.truncation`. The basis
  comes from the Gram matrix of the short side (one ``syrk``): a full
  ``eigh`` for small ``s``, a randomized subspace iteration on the Gram (a few
  GEMMs) when ``s >= 1024`` and the needed rank is a small part of ``s``, and
  an adaptive randomized range finder on ``M`` itself (blocked QB) when ``s``
  is too large for a Gram matrix (``s > 8192``, e.g. the second unfolding of a
  full-size BTF). Float32 is used when the step's budget is at least ``1e-4``
  of ``||M||^2`` (float32 rounding of the measured energy is then far below the
  budget), float64 below that, and an exact float64 SVD when even a float64
  Gram could not resolve the tail (``< 1e-11``, e.g. ``eps = 0``).
- Whatever method picked the basis, the discarded energy is *measured*:
  ``||M||^2 - ||U^T M||^2`` with an orthonormal ``U`` (re-orthonormalised in
  float64), accumulated in float64. If it exceeds the step's budget the rank
  grows until it fits, so the guarantee never rests on estimated eigenvalues.
  The reported ``error`` is the root of the summed measured energies over
  ``||A||``: the exact TT error, because the left cores are orthonormal, up to
  float rounding (the measurement has an absolute floor of about
  ``sqrt(N * 1e-7)`` in float32 and the cores are rounded to float32 once).
- The input is read in blocks converted to the compute dtype on the fly, so a
  uint8 input never gets a full-size float32 copy, and a mode order is applied
  by a strided view, not a permuted copy. Each step checks its planned working
  set (from the shapes and the worst-case rank) with
  :func:`ttcore._validate.check_memory` before it allocates.
- Progress is reported between blocks of every pass (Gram, projection, range
  finder), so cancellation takes effect within one block's work; the only
  uninterruptible calls are LAPACK's (one ``eigh`` of at most ``8192 x 8192``).
  Messages end with an ETA (:func:`ttcore.progress.with_eta`).
- The sweep may run right to left (``sweep="right"``; ``"auto"`` picks it for a
  BTF in order x, y, c, v, l): step ``k`` truncates ``M = (i_0..i_{k-1}) x
  (i_k, r_{k+1})`` as ``C V^T`` with ``V`` orthonormal from the Gram of the
  short column side. The first projection ``A V`` (a whole input's worth of
  rows) is never stored - step 2 applies ``V`` to each input block as it
  reads it - so at full size the largest array is step 2's ``C`` (196608 x
  R3). Left to right, the same BTF's second unfolding is 59392 x 19683 at
  R1 = 232 (the x mode barely compresses), far beyond a Gram and slow for the
  range finder (measured: > 12 min unfinished vs about 1 min right to left).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from ..._validate import ToleranceWarning, check_array, check_eps, check_memory, check_order
from ...linalg import operands
from ...linalg.norms import sq_norm
from ...linalg.operands import Matrix, Rows
from ...linalg.threads import BlasThreads, blas_threads, check_threads
from ...linalg.truncation import truncate
from ...progress import ProgressCallback, report, scaled, with_eta
from .rounding import Budget, check_budget, step_allowance
from .train import TensorTrain

__all__ = ["tt_svd"]

log = logging.getLogger(__name__)


def tt_svd(
    array: ArrayLike,
    eps: float,
    order: Sequence[int] | None = None,
    max_rank: int | None = None,
    progress: ProgressCallback | None = None,
    *,
    budget: Budget = "adaptive",
    dtype: DTypeLike = np.float32,
    sweep: Literal["auto", "left", "right"] = "auto",
    threads: BlasThreads = "auto",
) -> TensorTrain:
    """Compress a dense tensor into a tensor train with relative error at most ``eps``.

    Parameters
    ----------
    array
        Dense N-mode array (uint8, any integer or float dtype). It is read in
        blocks converted to ``dtype``; no converted or permuted full copy is made.
    eps
        Relative tolerance in [0, 1): ``||A - TT||_F <= eps ||A||_F`` whenever
        ``max_rank`` does not bind.
    order
        Mode order, a permutation of the axes (default: the axes as they are).
        Core ``k`` of the result belongs to axis ``order[k]``.
    max_rank
        Optional cap on every TT rank. When it binds, the error may exceed
        ``eps``; the achieved error is still reported exactly (``error``) and
        ``rank_capped`` is set.
    progress
        ``progress(fraction, message)``; returning ``False`` cancels (raises
        :class:`ttcore.Cancelled`, nothing is returned or kept).
    budget
        ``"adaptive"`` (default): each step may discard the still unused part of
        the total budget ``eps^2 ||A||^2`` divided by the number of remaining
        steps, so budget an early step did not need goes to later ones.
        ``"uniform"``: every step discards at most ``eps^2 ||A||^2 / (N-1)``
        (Oseledets' ``eps / sqrt(N-1)`` threshold). Both guarantee ``eps``.
    dtype
        Compute and storage dtype of the cores: float32 (default) or float64.
    sweep
        ``"left"``: the classic left-to-right TT-SVD (left-orthonormal cores, the
        norm in the last core). ``"right"``: right to left (right-orthonormal
        cores, the norm in the first core; its first projection is never
        stored). Same guarantee, same exact error; ranks may differ slightly.
        ``"auto"`` (default) takes the direction whose second step - the last
        one on a whole input's worth of values - has the smaller short side in
        the worst case: right to left for a BTF in order x, y, c, v, l.
    threads
        BLAS threads for the job: ``"auto"`` (default) takes the cores other processes
        leave free, at least 1 and at most what BLAS is configured for
        (:func:`ttcore.linalg.threads.auto_threads`; one thread, unprobed, below
        ``2**24`` values) - on a loaded 2-core machine 2 OpenBLAS threads made a TT-SVD
        10x slower than 1; an integer: that many; ``None``: BLAS as configured. The
        previous count is restored afterwards.

    Returns
    -------
    TensorTrain
        With ``error`` = ``sqrt(sum of discarded energies) / ||A||`` (exact up to
        float rounding), ``norm`` = ``||A||``, ``rank_capped`` and ``methods``
        (the factorisation used per step).

    Raises
    ------
    ValueError
        Bad array (0-d, empty, NaN/Inf), ``eps`` outside [0, 1), ``order`` not a
        permutation, ``max_rank < 1``, a dtype other than float32/float64 or ``threads``
        neither ``"auto"``, a positive integer nor ``None``.
    InsufficientMemoryError
        When a step's planned working set does not fit (raised before it allocates).
    Cancelled
        When ``progress`` asked to stop.
    """
    a = check_array(array)
    eps = check_eps(eps)
    perm = check_order(order, a.ndim)
    cdtype = np.dtype(dtype)
    if cdtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {cdtype}")
    if max_rank is not None:
        if int(max_rank) != max_rank or max_rank < 1:
            raise ValueError(f"max_rank must be a positive integer or None, got {max_rank!r}")
        max_rank = int(max_rank)
    budget = check_budget(budget)
    if sweep not in ("auto", "left", "right"):
        raise ValueError(f"sweep must be 'auto', 'left' or 'right', got {sweep!r}")
    if a.dtype == np.bool_:
        a = a.view(np.uint8)
    check_threads(threads)
    progress = with_eta(progress)
    with blas_threads(threads, a.size) as n_threads:
        log.debug("TT-SVD: BLAS threads %s", "as configured" if n_threads is None else n_threads)
        return _tt_svd(a, eps, perm, max_rank, progress, budget, cdtype, sweep)


def _tt_svd(a: np.ndarray, eps: float, perm: tuple[int, ...], max_rank: int | None,
            progress: ProgressCallback | None, budget: Budget, cdtype: np.dtype,
            sweep: Literal["auto", "left", "right"]) -> TensorTrain:
    """:func:`tt_svd` after validation, with BLAS threads set."""
    view = a.transpose(perm)  # strided view: no permuted copy
    if sweep == "auto":
        sweep = _choose_sweep(view.shape) if view.ndim < 4 else _sampled_sweep(view, eps,
                                                                                max_rank)
    what = f"TT-SVD of a {a.shape} {a.dtype} array"
    if sweep == "right" and view.ndim >= 2:
        log.info("TT-SVD of %s (%s), order %s, eps %g, budget %s, right to left", a.shape,
                 a.dtype, perm, eps, budget)
        run = _tt_svd_right(view, eps, max_rank, cdtype, progress, budget, what)
    else:
        log.info("TT-SVD of %s (%s), order %s, eps %g, budget %s", a.shape, a.dtype, perm,
                 eps, budget)
        run = _tt_svd_left(view, eps, max_rank, cdtype, progress, budget, what)
    cores, methods, norm2, spent, capped = run
    return _finish_tt(cores, perm, eps, max_rank, norm2, spent, capped, methods, progress)


def _tt_svd_left(view: np.ndarray, eps: float, max_rank: int | None, cdtype: np.dtype,
                 progress: ProgressCallback | None, budget: Budget, what: str
                 ) -> tuple[list[np.ndarray], list[str], float, float, bool]:
    """Left-to-right TT-SVD of ``view`` (already in TT order): step ``k`` truncates
    ``M = (r_k, i_k) x (i_{k+1} ..)`` as ``U C``, ``U`` the core and ``C`` the next step's
    matrix. Returns ``(cores, methods, norm2, spent, capped)``."""
    dims = view.shape
    nd = len(dims)
    # plan the first step from the shapes: blocks, the first C matrix (worst case rank n0)
    first_rows = dims[0]
    first_cols = int(np.prod(dims[1:], dtype=np.int64))
    r1_max = min(first_rows, first_cols, max_rank or first_rows)
    check_memory(r1_max * first_cols * cdtype.itemsize
                 + 3 * operands.block_elems(view.size) * cdtype.itemsize, what)
    report(progress, 0.0, "TT-SVD: starting")
    mat = Matrix(view if nd > 1 else view.reshape(dims[0], 1))
    norm2: float | None = None  # ||A||^2, measured during the first Gram pass

    cores: list[np.ndarray] = []
    methods: list[str] = []
    spent = 0.0
    capped_any = False
    r_prev = 1
    cur_norm2: float | None = None
    n_steps = nd - 1
    for k in range(n_steps):
        rel = _step_budget(eps, norm2, cur_norm2, spent, k, n_steps, budget)
        label = f"TT-SVD step {k + 1}/{n_steps}"
        sub = None if progress is None else scaled(progress, *_step_fraction(dims, k))
        tr = truncate(mat, cur_norm2, rel, max_rank, cdtype, sub, label)
        if norm2 is None:
            norm2 = tr.norm2
        r = tr.rank
        cores.append(tr.basis.reshape(r_prev, dims[k], r))
        methods.append(tr.method)
        spent += tr.discarded
        capped_any |= tr.capped
        log.debug("%s: rank %d, discarded %.4g (%.3g of the step's budget, %s)", label, r,
                  tr.discarded, tr.discarded / max(rel * tr.norm2, 1e-300), tr.method)
        cur_norm2 = tr.c_norm2
        if k + 1 < n_steps:
            mat = Matrix(tr.coef.reshape(r * dims[k + 1], -1))
        else:
            cores.append(tr.coef.reshape(r, dims[k + 1], 1))
        r_prev = r
        del tr
    if nd == 1:
        cores.append(np.ascontiguousarray(view, dtype=cdtype).reshape(1, dims[0], 1))
        methods.append("none")
        norm2 = sq_norm(cores[0])
    assert norm2 is not None
    return cores, methods, norm2, spent, capped_any


def _step_budget(eps: float, norm2: float | None, cur_norm2: float | None, spent: float,
                 step: int, n_steps: int, budget: Budget) -> float:
    """What step ``step`` may discard, as a fraction of its matrix's energy ``cur_norm2``.

    The first step runs before ``||A||^2 = norm2`` is known: both budgets give it
    ``eps^2 / n_steps``.
    """
    if norm2 is None:
        return eps * eps / n_steps
    allowance = step_allowance(eps * eps * norm2, spent, step, n_steps, budget)
    return allowance / cur_norm2 if cur_norm2 else 1.0


def _finish_tt(cores: list[np.ndarray], perm: tuple[int, ...], eps: float,
               max_rank: int | None, norm2: float, spent: float, capped_any: bool,
               methods: list[str], progress: ProgressCallback | None) -> TensorTrain:
    report(progress, 1.0, "TT-SVD: done")
    error = math.sqrt(spent / norm2) if norm2 > 0 else 0.0
    if not capped_any and error > eps:
        warnings.warn(f"float rounding left the relative error at {error:.6g}, above "
                      f"eps={eps:g}; compress with dtype=float64 for a strict bound",
                      ToleranceWarning, stacklevel=3)
    if capped_any and error > eps:
        warnings.warn(f"max_rank={max_rank} binds: the achieved relative error {error:.4g} "
                      f"exceeds eps={eps:g}; raise max_rank to meet the tolerance",
                      ToleranceWarning, stacklevel=4)
    return TensorTrain(cores, perm, error=error, norm=math.sqrt(norm2), rank_capped=capped_any,
                       eps=eps, methods=tuple(methods))


def _step_work(dims: Sequence[int], k: int, r: int) -> list[float]:
    """Work model of steps ``k, k+1, ...`` (sweep order) given the rank ``r`` entering step ``k``.

    Gram pass ``m n s`` plus ``10 s^3`` for the eigensolver per step; a later
    rank is guessed as half its worst case (the ETA is re-planned once known).
    """
    size = float(r) * float(np.prod(dims[k:], dtype=np.float64))
    work = []
    for j in range(k, len(dims) - 1):
        m = r * dims[j]
        n = max(1.0, size / m)
        s = min(m, n)
        work.append(m * n * s + 10.0 * s ** 3)
        r = max(1, int(s) // 2)
        size = r * n
    return work


def _step_fraction(dims: Sequence[int], k: int) -> tuple[float, float]:
    """Share of the progress range for step ``k`` from a worst-case work model."""
    work = []
    r = 1
    size = int(np.prod(dims, dtype=np.float64))
    for j in range(len(dims) - 1):
        m = r * dims[j]
        n = max(1, size // m)
        s = min(m, n)
        work.append(float(m) * n * s + float(s) ** 3)
        r = s
        size = r * n
    tot = sum(work) or 1.0
    lo = sum(work[:k]) / tot
    return lo, lo + work[k] / tot



def _tt_svd_right(view: np.ndarray, eps: float, max_rank: int | None, cdtype: np.dtype,
                  progress: ProgressCallback | None, budget: Budget, what: str
                  ) -> tuple[list[np.ndarray], list[str], float, float, bool]:
    """Right-to-left TT-SVD of ``view`` (already in TT order, ``ndim >= 2``).

    Step ``j`` truncates ``M = (i_0 .. i_{k-1}) x (i_k, r_{k+1})`` for ``k = N-1 .. 1``
    as ``C V^T`` with ``V`` orthonormal; ``V^T`` becomes core ``k`` and ``C`` is
    the next step's matrix. The first projection ``A V`` (a whole input's worth
    of rows) is never stored: the second step applies ``V`` to each input block
    as it reads it. The error composes exactly as in the left sweep (the right
    cores are orthonormal). Returns ``(cores, methods, norm2, spent, capped)``.
    """
    dims = view.shape
    nd = len(dims)
    # plan the largest stored projection: step 2's C (worst-case rank)
    if nd >= 3:
        rows = int(np.prod(dims[:-2], dtype=np.int64))
        r_max = min(rows, dims[-2] * dims[-1], max_rank or rows)
    else:
        rows, r_max = dims[0], min(dims[0], dims[1], max_rank or dims[0])
    check_memory(rows * r_max * cdtype.itemsize + 3 * operands.block_elems(view.size) * 8,
                 what)
    report(progress, 0.0, "TT-SVD: starting (right to left)")
    n_steps = nd - 1
    cores: list[np.ndarray | None] = [None] * nd
    methods: list[str] = []
    spent = 0.0
    capped_any = False
    norm2: float | None = None
    cur_norm2: float | None = None
    op = Rows(view, nd - 1)
    r_next = 1
    done = 0.0
    for j in range(n_steps):
        k = nd - 1 - j  # core being formed
        rel = _step_budget(eps, norm2, cur_norm2, spent, j, n_steps, budget)
        label = f"TT-SVD step {j + 1}/{n_steps} (right to left)"
        sub = None
        if progress is not None:
            # re-planned with the ranks found so far, so the ETA sharpens step by step
            work = _step_work(dims[::-1], j, r_next)
            lo, done = done, done + (1.0 - done) * work[0] / (sum(work) or 1.0)
            sub = scaled(progress, lo, done)
        # the first step of a >= 3-mode tensor keeps only V: step 2 reads A V on the fly
        lazy = j == 0 and nd >= 3
        # after the lazy step, ||A V|| is measured in the next Gram pass from the very
        # operator (V as stored) rather than taken from the float64 trace
        tr = truncate(op, None if j == 1 and nd >= 3 else cur_norm2, rel, max_rank, cdtype, sub,
                      label, side="right", keep_c=not lazy, last=k == 1)
        if norm2 is None:
            norm2 = tr.norm2
        r = tr.rank
        cores[k] = np.ascontiguousarray(tr.basis.T).reshape(r, dims[k], r_next)
        methods.append(tr.method)
        spent += tr.discarded
        capped_any |= tr.capped
        log.debug("%s: rank %d, discarded %.4g (%s)", label, r, tr.discarded, tr.method)
        cur_norm2 = tr.c_norm2
        if lazy:
            op = Rows(view, nd - 2, right=tr.basis)
        elif k > 1:
            op = Rows(tr.coef.reshape(*dims[:k], r), k - 1)
        else:
            cores[0] = tr.coef.reshape(1, dims[0], r)
        r_next = r
        del tr
    methods.reverse()  # per core boundary, left to right like the left sweep
    assert norm2 is not None
    return [c for c in cores if c is not None], methods, norm2, spent, capped_any


def _choose_sweep(dims: Sequence[int]) -> Literal["left", "right"]:
    """The direction whose second step is cheaper in the worst case.

    The first two steps work on a whole input's worth of values, so their
    short sides dominate the cost: ``min(I_0 I_1, rest)`` from the left,
    ``min(I_{N-2} I_{N-1}, rest)`` from the right (a BTF x, y, c, v, l:
    19683 vs 6561). Ties go to the left.
    """
    if len(dims) < 4:
        return "left"
    size = float(np.prod(dims, dtype=np.float64))
    left = min(dims[0] * dims[1], size / (dims[0] * dims[1]))
    right = min(dims[-1] * dims[-2], size / (dims[-1] * dims[-2]))
    return "right" if right < left else "left"


#: Elements of the slab :func:`_sampled_sweep` reads at each end (float32: 32 MiB).
_SAMPLE_ELEMS = 1 << 23


def _end_rank(view: np.ndarray, end: Literal["left", "right"], rel: float,
              max_rank: int | None) -> int:
    """The first step's rank from that end, estimated on a slab of the other end's axis.

    The Gram of the end mode's unfolding is summed over every ``k``-th index of the far
    axis (at most :data:`_SAMPLE_ELEMS` values and an eighth of the input, so the float32
    slab never approaches a full copy), and the rank is the smallest whose eigenvalue tail
    fits ``rel`` of its trace.
    """
    end_axis, far = (0, view.ndim - 1) if end == "left" else (view.ndim - 1, 0)
    n_far = view.shape[far]
    per_index = max(1, view.size // n_far)
    take = max(1, min(n_far, min(_SAMPLE_ELEMS, view.size // 8) // per_index))
    sel = [slice(None)] * view.ndim
    sel[far] = slice(0, n_far, max(1, n_far // take))
    part = np.moveaxis(np.asarray(view[tuple(sel)], dtype=np.float32), end_axis, 0)
    mat = part.reshape(part.shape[0], -1)
    lam = np.linalg.eigvalsh((mat @ mat.T).astype(np.float64))[::-1].clip(0.0, None)
    tail = lam.sum() - np.cumsum(lam)
    fits = np.flatnonzero(tail <= rel * lam.sum())
    r = int(fits[0]) + 1 if fits.size else lam.size
    return min(r, max_rank or r)


def _sampled_sweep(view: np.ndarray, eps: float, max_rank: int | None
                   ) -> Literal["left", "right"]:
    """The direction whose first two steps cost less, from first-step ranks estimated on
    a sample (:func:`_end_rank`) instead of the worst case of :func:`_choose_sweep`.

    The first two steps work on a whole input's worth of values; the second one's Gram
    (``s^2 l`` for short side ``s`` and long side ``l``) dominates, and its short side is
    ``I_0 R_1`` from the left but ``I_{N-2} R_{N-1}`` from the right. Measured on the
    64 x 64 x 3 x 81 x 81 corduroy at eps 0.03: ``R_1`` = 57 of 64 (the x mode barely
    compresses) but ``R_4`` = 28 of 81, so the right sweep's second Gram is 2268 wide
    against 3648 - 5x less work (7.5 s against 24 s of CPU for the whole TT-SVD, and
    fewer parameters, 2.05 M against 2.82 M) - where the worst case (4096 against 6561)
    picked the left one. Short sides above the Gram limit (the range finder) count 4x.
    """
    dims = view.shape
    size = float(np.prod(dims, dtype=np.float64))
    rel = eps * eps / (len(dims) - 1)

    def cost(d_end: int, r: int, d_next: int) -> float:
        first = d_end * d_end * (size / d_end)
        m = d_next * r
        n = size / (d_end * d_next)
        short, long_ = min(m, n), max(m, n)
        return first + short * short * long_ * (4.0 if short > 8192 else 1.0)

    left = cost(dims[0], _end_rank(view, "left", rel, max_rank), dims[1])
    right = cost(dims[-1], _end_rank(view, "right", rel, max_rank), dims[-2])
    log.debug("sweep: estimated work %.3g from the left, %.3g from the right", left, right)
    return "right" if right < left else "left"
