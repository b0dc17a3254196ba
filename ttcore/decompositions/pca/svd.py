"""The PCA / matrix-SVD baseline: a truncated SVD of the tensor's matrix unfolding.

:func:`pca` unfolds the tensor as (leading ``split`` axes) x (the rest) - for a BTF
(x, y, c) x (v, l) - and truncates it with the shared ladder of
:func:`ttcore.linalg.truncation.truncate` (left side, ``M ~ U C``): to the smallest number of
components whose *measured* discarded energy is within ``eps^2 ||M||^2``, or to exactly
``components``. With a ``group_axis`` (the colour axis, as Bonn's DFMF does per channel) each
index along it is unfolded and truncated on its own, each to ``eps`` of its own norm, so the
whole stays within ``eps``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numpy.typing import DTypeLike

from ..._validate import ToleranceWarning, check_array, check_eps
from ...linalg.operands import Matrix
from ...linalg.truncation import truncate
from ...progress import ProgressCallback, report, scaled
from .value import MatrixSVD, unfolding

__all__ = ["pca"]


def pca(array: np.ndarray, eps: float | None = None, components: int | None = None, *,
        split: int = 3, group_axis: int | None = None, dtype: DTypeLike = np.float32,
        progress: ProgressCallback | None = None) -> MatrixSVD:
    """Truncated SVD of ``array`` unfolded as ``prod(shape[:split]) x prod(shape[split:])``.

    Parameters
    ----------
    array
        The tensor (any real dtype; a C-contiguous array is unfolded without a copy).
    eps
        Relative Frobenius tolerance in [0, 1): the fewest components whose measured error is
        at most ``eps``.
    components
        The number of components (per group): exactly this many (or all there are) when
        ``eps`` is not given, a cap when it is.
    split
        Rows are the axes ``0 .. split-1``.
    group_axis
        ``None``, or a row axis truncated index by index (one factorisation per colour).
    dtype
        Dtype of the factors (float32 or float64).
    progress
        ``progress(fraction, message)``; may cancel.

    Returns
    -------
    MatrixSVD
        With ``error`` the measured relative error and ``norm`` the input's norm.

    Raises
    ------
    ValueError
        For an empty array or one holding NaN or Inf (as every kernel: a LAPACK SVD of
        non-finite values may never return), a bad ``eps`` or ``components``.

    Warns
    -----
    ToleranceWarning
        When ``components`` binds and the error exceeds ``eps``.
    """
    a = check_array(array)
    if eps is None and components is None:
        raise ValueError("give eps or components")
    if eps is not None:
        eps = check_eps(eps)
    if components is not None and int(components) < 1:
        raise ValueError(f"components must be at least 1, got {components}")
    dt = np.dtype(dtype)
    _, row_dims, col_dims, count = unfolding(a.shape, split, group_axis)
    m, n = math.prod(row_dims), math.prod(col_dims)
    groups: list[int | None] = [None] if group_axis is None else list(range(count))
    bases, coefs, norm2, discarded, capped = [], [], 0.0, 0.0, False
    for k, g in enumerate(groups):
        part = a if g is None else a[(slice(None),) * int(group_axis or 0) + (g,)]
        label = "PCA" if g is None else f"PCA channel {g}"
        sub = scaled(progress, k / len(groups), (k + 1) / len(groups))
        tr = truncate(Matrix(part.reshape(m, n)), None, 0.0 if eps is None else eps * eps,
                      None if components is None else int(components), dt, sub, label,
                      fixed_rank=eps is None)
        bases.append(tr.basis)
        coefs.append(tr.coef)
        norm2 += tr.norm2
        discarded += tr.discarded
        capped |= tr.capped
    report(progress, 1.0, "PCA: done")
    error = math.sqrt(discarded / norm2) if norm2 > 0 else 0.0
    if eps is not None and capped and error > eps:
        warnings.warn(f"components={components} binds: the achieved relative error "
                      f"{error:.4g} exceeds eps={eps:g}; raise components to meet the "
                      "tolerance", ToleranceWarning, stacklevel=2)
    return MatrixSVD(a.shape, bases, coefs, split=split, group_axis=group_axis, error=error,
                     norm=math.sqrt(norm2))

