"""The Tucker's entry in the registry of methods (:mod:`ttcore.methods`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...methods import DEFAULT_EPS, Kernel, Method, Param, register
from ...progress import ProgressCallback
from .hooi import tucker
from .ranks import DEFAULT_RATIO_POINTS, sweep_ratios
from .value import Tucker

__all__ = ["METHOD"]


def _compress(array: np.ndarray, *, eps: float | None, ranks: Any, order: tuple[int, ...],
              progress: ProgressCallback | None, iters: int = 3
              ) -> tuple[Tucker, dict[str, Any]]:
    """HOSVD + HOOI for :func:`ttcore.codec.compress`; order-invariant (``order`` unused)."""
    rk = None if ranks is None else ([int(ranks)] * array.ndim
                                     if isinstance(ranks, (int, np.integer))
                                     else [int(r) for r in ranks])
    dec = tucker(array, ranks=rk, eps=eps, iters=iters, progress=progress)
    return dec, {"ranks": rk, "iters": int(iters)}


def _kernel(array: np.ndarray, eps: float, limit: int | None) -> Tucker:
    """HOSVD + HOOI of any array for the stability matrix: to ``eps``, or with ranks
    ``limit`` in every mode (fixed ranks: no tolerance)."""
    if limit is None:
        return tucker(array, eps=eps)
    return tucker(array, ranks=(limit,) * array.ndim)


METHOD = register(Method(
    name="tucker", label="N-SVD (Tucker)", short="Tucker", summary="N-SVD",
    colour="#d62728", marker="s", decomposition=Tucker, compress=_compress,
    params=(Param("eps", "tolerance", DEFAULT_EPS, "relative error tolerance in [0, 1)"),
            Param("ranks", "ranks", None, "R,R,3,r,r", hint="R,R,3,r,r (one per axis)",
                  counts=(1, 5)),
            Param("iters", default=3, help="HOOI iterations")),
    order_sensitive=False, baseline=True, row_label="N-SVD", sweep=sweep_ratios,
    sweep_axis="ratio", sweep_points=DEFAULT_RATIO_POINTS, kernel=Kernel(_kernel, "fixed")))
