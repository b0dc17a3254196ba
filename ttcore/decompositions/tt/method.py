"""The TT's entry in the registry of methods (:mod:`ttcore.methods`)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from ..._validate import ToleranceWarning
from ...methods import DEFAULT_EPS, Kernel, Method, Param, register
from ...progress import ProgressCallback
from ..base import Decomposition
from .match import match_train
from .rounding import Budget
from .svd import tt_svd
from .sweep import DEFAULT_EPS_POINTS, sweep_train
from .train import TensorTrain

__all__ = ["METHOD"]


def _compress(array: np.ndarray, *, eps: float | None, ranks: Any, order: tuple[int, ...],
              progress: ProgressCallback | None, budget: Budget = "adaptive"
              ) -> tuple[TensorTrain, dict[str, Any]]:
    """TT-SVD for :func:`ttcore.codec.compress`: ``ranks`` is one rank cap; with ranks only
    (``eps`` None) the cap is meant to bind and the error is measured, not warned about."""
    if ranks is not None and not isinstance(ranks, (int, np.integer)):
        raise ValueError(f"TT ranks are one rank cap (an int), got {ranks!r}")
    settings = {"ranks": None if ranks is None else int(ranks), "budget": budget}
    with warnings.catch_warnings():
        if eps is None:
            warnings.simplefilter("ignore", ToleranceWarning)
        dec = tt_svd(array, 0.0 if eps is None else eps, order=order,
                     max_rank=None if ranks is None else int(ranks), progress=progress,
                     budget=budget)
    return dec, settings


def _kernel(array: np.ndarray, eps: float, limit: int | None) -> TensorTrain:
    """TT-SVD of any array for the stability matrix: ``limit`` caps every bond."""
    return tt_svd(array, eps, max_rank=limit)


def _fallbacks(dec: Decomposition) -> tuple[str, ...]:
    """The factorisations a train's steps used beyond the default float32 Gram
    (:attr:`TensorTrain.methods`)."""
    used = dec.methods if isinstance(dec, TensorTrain) else ()
    return tuple(sorted({m for m in used if m not in ("gram32", "none")}))


METHOD = register(Method(
    name="tt", label="TT", short="TT", summary="tensor train",
    colour="#1f77b4", marker="o", decomposition=TensorTrain, compress=_compress,
    params=(Param("eps", "tolerance", DEFAULT_EPS, "relative error tolerance in [0, 1)"),
            Param("ranks", "ranks", None, "one rank cap R",
                  hint="one rank cap (e.g. --ranks 64)"),
            Param("budget", default="adaptive", help="TT-SVD error budget",
                  choices=("adaptive", "uniform"))),
    order_sensitive=True, match=match_train, sweep=sweep_train, sweep_axis="tolerance",
    sweep_points=DEFAULT_EPS_POINTS,
    kernel=Kernel(_kernel, "cap", _fallbacks)))
