"""The value a truncation returns (:class:`Truncation`), apart from the algorithms."""

from __future__ import annotations

import numpy as np

__all__ = ["Truncation"]


class Truncation:
    """One truncated factorisation.

    ``side="left"``: ``M ~ basis @ coef`` (``basis`` ``m x r`` orthonormal, ``coef``
    ``r x n``). ``side="right"``: ``M ~ coef @ basis.T`` (``basis`` ``n x r`` orthonormal,
    ``coef`` ``m x r``; ``0 x r`` when not kept).

    Attributes
    ----------
    norm2
        ``||M||^2`` (float64).
    kept
        ``||M||^2`` minus the measured discarded energy.
    discarded
        The measured discarded energy.
    c_norm2
        ``||coef||^2`` of the coefficients as returned (what a next step measures against).
    capped
        Whether ``max_rank`` bound and the budget was missed.
    method
        ``"gram32"``/``"gram64"`` (+ ``"r"``: randomized partial eigensolver),
        ``"rand32"``/``"rand64"`` (range finder), ``"svd64"``; ``"-fallback"`` appended
        after a LAPACK failure.
    """

    def __init__(self, basis: np.ndarray, coef: np.ndarray, norm2: float, kept: float,
                 capped: bool, method: str, c_norm2: float) -> None:
        self.basis, self.coef, self.capped, self.method = basis, coef, capped, method
        self.norm2, self.kept, self.c_norm2 = norm2, kept, c_norm2
        self.discarded = max(0.0, norm2 - kept)

    @property
    def rank(self) -> int:
        return int(self.basis.shape[1])
