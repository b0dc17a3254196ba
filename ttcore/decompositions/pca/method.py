"""The PCA's entry in the registry of methods (:mod:`ttcore.methods`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...methods import DEFAULT_EPS, Kernel, Method, Param, register
from ...progress import ProgressCallback
from .match import DEFAULT_RATIO_POINTS, match_pca, sweep_pca
from .svd import pca
from .value import MatrixSVD

__all__ = ["METHOD"]

#: The colour axis of a BTF (x, y, c, v, l): ``channels="separate"`` truncates along it.
_COLOUR_AXIS = 2


def _compress(array: np.ndarray, *, eps: float | None, ranks: Any, order: tuple[int, ...],
              progress: ProgressCallback | None, channels: str = "joint"
              ) -> tuple[MatrixSVD, dict[str, Any]]:
    """Truncated SVD of the (x, y, c) x (v, l) unfolding for :func:`ttcore.codec.compress`
    (``ranks``: the number of components); order-invariant (``order`` unused)."""
    if ranks is not None and not isinstance(ranks, (int, np.integer)):
        raise ValueError(f"PCA takes one number of components (an int), got {ranks!r}")
    dec = pca(array, eps, None if ranks is None else int(ranks), split=3,
              group_axis=_COLOUR_AXIS if channels == "separate" else None, progress=progress)
    return dec, {"components": None if ranks is None else int(ranks), "channels": channels}


def _kernel(array: np.ndarray, eps: float, limit: int | None) -> MatrixSVD:
    """Truncated SVD of any array for the stability matrix: rows are the first half of the
    modes (the first 3 of a BTF's 5, as :func:`_compress`), ``limit`` caps the components."""
    return pca(array, eps, limit, split=(array.ndim + 1) // 2)


METHOD = register(Method(
    name="pca", label="PCA (matrix SVD)", short="PCA", summary="matrix SVD baseline",
    colour="#2ca02c", marker="^", decomposition=MatrixSVD, compress=_compress,
    params=(Param("eps", "tolerance", DEFAULT_EPS, "relative error tolerance in [0, 1)"),
            Param("components", "ranks", None, "K components of the (x,y,c) x (v,l) SVD",
                  hint="one number of components (e.g. --components 16)",
                  flag="--components"),
            Param("channels", default="joint", help="one SVD, or one per colour channel",
                  choices=("joint", "separate"))),
    order_sensitive=False, match=match_pca, sweep=sweep_pca, sweep_axis="ratio",
    sweep_points=DEFAULT_RATIO_POINTS, kernel=Kernel(_kernel, "cap"),
    position=1))    # listed after the paper's two methods (the TT stays the default)
