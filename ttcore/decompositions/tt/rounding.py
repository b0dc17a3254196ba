"""TT rounding (recompression without the dense tensor) and the error budget it shares with
the TT-SVD."""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..._validate import ToleranceWarning, check_eps
from ...linalg.norms import sq_norm
from ...linalg.operands import Matrix
from ...linalg.truncation import truncate
from ...progress import ProgressCallback, report

if TYPE_CHECKING:
    from .train import TensorTrain

__all__ = ["Budget", "bond_spectra", "check_budget", "predict_rounding", "round_train",
           "step_allowance"]

Budget = Literal["adaptive", "uniform"]


def check_budget(budget: str) -> Budget:
    """``budget`` if it is ``"adaptive"`` or ``"uniform"``.

    Raises
    ------
    ValueError
        Otherwise.
    """
    if budget not in ("adaptive", "uniform"):
        raise ValueError(f"budget must be 'adaptive' or 'uniform', got {budget!r}")
    return budget  # type: ignore[return-value]


def step_allowance(total: float, spent: float, step: int, n_steps: int, budget: Budget) -> float:
    """Energy step ``step`` of ``n_steps`` may discard out of ``total`` (``spent`` so far).

    ``"uniform"``: ``total / n_steps``; ``"adaptive"``: the unused rest over the steps left.
    """
    if budget == "uniform":
        return total / n_steps
    return max(0.0, total - spent) / (n_steps - step)


def _orthogonalize_right(cores: list[np.ndarray]) -> None:
    """Right-to-left QR sweep in place: cores 1..N-1 right-orthonormal, the norm in core 0."""
    for k in range(len(cores) - 1, 0, -1):
        r, n, s = cores[k].shape
        q, rr = np.linalg.qr(cores[k].reshape(r, n * s).T)
        cores[k] = q.T.reshape(-1, n, s)
        cores[k - 1] = np.tensordot(cores[k - 1], rr.T, axes=(2, 0))


def bond_spectra(tt: TensorTrain) -> list[np.ndarray]:
    """Squared singular values (float64, descending) of ``tt``'s unfolding at every bond.

    The canonical form's (a QR sweep, then an untruncated SVD sweep): exactly the spectra a
    rounding's first step sees, and close to what its later steps see (a truncation only
    shrinks them), so :func:`predict_rounding` tells a rounding's ranks without running it.
    """
    cores = [c.astype(np.float64) for c in tt._fcores]
    _orthogonalize_right(cores)
    out = []
    for k in range(len(cores) - 1):
        r, n, s = cores[k].shape
        q, rr = np.linalg.qr(cores[k].reshape(r * n, s))  # the SVD of the small R only
        u, sv, vt = np.linalg.svd(rr)
        out.append(sv ** 2)
        cores[k] = (q @ u).reshape(r, n, -1)
        cores[k + 1] = np.tensordot(sv[:, None] * vt, cores[k + 1], axes=(1, 0))
    return out


def predict_rounding(spectra: list[np.ndarray], eps: float, budget: Budget = "adaptive"
                     ) -> tuple[tuple[int, ...], float]:
    """The ranks and the relative error (against the train) of ``round(eps)`` predicted from
    :func:`bond_spectra`: each bond keeps the fewest singular values whose tail fits its
    allowance (the same budget rule as the rounding)."""
    norm2 = float(spectra[0].sum()) if spectra else 0.0
    total, spent, ranks = eps * eps * norm2, 0.0, []
    for k, lam in enumerate(spectra):
        allowance = step_allowance(total, spent, k, len(spectra), budget)
        tail = np.maximum(lam.sum() - np.cumsum(lam), 0.0)  # tail[r-1]: discarded at rank r
        fits = np.flatnonzero(tail <= allowance)
        r = max(1, int(fits[0]) + 1 if fits.size else lam.size)
        spent += float(tail[r - 1])
        ranks.append(r)
    return tuple(ranks), math.sqrt(spent / norm2) if norm2 > 0 else 0.0


def round_train(tt: TensorTrain, eps: float | None, max_rank: int | None, budget: Budget,
                relative_to: Literal["self", "original"],
                progress: ProgressCallback | None) -> tuple[list[np.ndarray], dict[str, Any]]:
    """The cores and the other constructor arguments of ``tt`` rounded (see
    :meth:`~ttcore.TensorTrain.round`, whose arguments these are)."""
    eps = check_eps(0.0 if eps is None else eps)
    if max_rank is not None and (int(max_rank) != max_rank or max_rank < 1):
        raise ValueError(f"max_rank must be a positive integer or None, got {max_rank!r}")
    budget = check_budget(budget)
    cores = [c.astype(np.float64) for c in tt._fcores]
    n_cores = len(cores)
    report(progress, 0.0, "TT rounding: orthogonalising")
    _orthogonalize_right(cores)
    norm2 = sq_norm(cores[0])
    # what this TT (as stored, storage cast included) is known to be away from the original
    base = None if tt.error is None else tt.error + tt.storage_error
    if relative_to == "original":
        if base is None or tt.norm is None:
            raise ValueError("relative_to='original' needs a TT with known error and norm")
        if eps < base:
            raise ValueError(
                f"eps {eps:g} is below this TT's error {base:g} against the original; "
                "a rounding cannot reduce the error")
        allowed = (eps - base) * tt.norm
        total = allowed * allowed
    elif relative_to == "self":
        total = eps * eps * norm2
    else:
        raise ValueError(f"relative_to must be 'self' or 'original', got {relative_to!r}")
    spent = 0.0
    capped = False
    dt = np.dtype(np.float64)
    for k in range(n_cores - 1):
        r, n, s = cores[k].shape
        allowance = step_allowance(total, spent, k, n_cores - 1, budget)
        cur = sq_norm(cores[k])
        mat = Matrix(cores[k].reshape(r * n, s))
        tr = truncate(mat, cur, allowance / cur if cur else 1.0, max_rank, dt, None,
                      f"TT rounding step {k + 1}")
        cores[k] = tr.basis.reshape(r, n, tr.rank)
        cores[k + 1] = np.tensordot(tr.coef, cores[k + 1], axes=(1, 0))
        spent += tr.discarded
        capped |= tr.capped
        report(progress, 0.3 + 0.7 * (k + 1) / n_cores, "TT rounding")
    e_round = math.sqrt(spent / norm2) if norm2 > 0 else 0.0
    if capped and spent > total * (1 + 1e-9):
        warnings.warn(f"max_rank={max_rank} binds: rounding discards more than eps={eps:g} "
                      "allows; the result's error states what was achieved",
                      ToleranceWarning, stacklevel=3)
    # ranks never increase: a QR can only keep or lower them, truncation too
    out_dtype = tt._fcores[0].dtype
    if base is None:
        error = None
    elif tt.norm and spent > 0:
        error = base + math.sqrt(spent) / tt.norm
    else:
        error = base
    exact = tt.error_exact and spent == 0.0 and tt.storage_error == 0.0
    report(progress, 1.0, "TT rounding: done")
    return [c.astype(out_dtype) for c in cores], dict(
        error=error, error_exact=exact, norm=tt.norm, rank_capped=tt.rank_capped or capped,
        rounding_error=e_round, eps=eps if relative_to == "original" else tt.eps,
        methods=tt.methods)
