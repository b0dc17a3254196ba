"""The tensor-train value object: cores in a mode order, errors, accounting, storage.

A tensor train of an N-mode tensor stores N cores ``G_k`` of shape
``(R_k, I_k, R_{k+1})`` with ``R_0 = R_N = 1``; one value is the product of one
matrix slice per core. The cores follow a *mode order* (a permutation of the
tensor's axes) chosen at compression time; every query of a
:class:`TensorTrain` takes indices in the tensor's own axis order. The queries
themselves live in :mod:`~ttcore.decompositions.tt.access`, the TT-SVD in
:mod:`~ttcore.decompositions.tt.svd`, the rounding in
:mod:`~ttcore.decompositions.tt.rounding`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import DTypeLike

from ..._validate import check_order
from ...progress import ProgressCallback
from ..base import balance_powers_of_two
from .access import TrainAccess
from .rounding import Budget, round_train

__all__ = ["TensorTrain"]


class TensorTrain(TrainAccess):
    """A tensor in tensor-train format, with the mode order it was compressed in.

    The object is immutable (the cores are read-only). Decoding works on float32
    (or float64) copies of float16 cores made once. Random access
    (:meth:`evaluate`, :meth:`fibers`) keeps products of leading and trailing
    cores (at most :attr:`cache_limit` elements each; for a BTF in order
    x, y, c, v, l the (x, y, c) and (v, l) halves) and answers a batch by
    gathering rows of them plus one GEMM per distinct index of any core in
    between; the plan is chosen by a cost model and the caches are bought
    rent-or-buy (:meth:`warm_up` builds them at once). :meth:`slice` contracts
    the cores in the cheapest order (matrix-chain dynamic programming).

    Parameters
    ----------
    cores
        ``N`` arrays of shape ``(R_k, I_k, R_{k+1})`` with ``R_0 = R_N = 1``, in
        TT order (core ``k`` belongs to tensor axis ``order[k]``).
    order
        The mode order (default identity).
    error
        Relative error with respect to the original tensor (see :attr:`error`).
    error_exact
        Whether ``error`` is exact (TT-SVD) or an upper bound (after rounding).
    norm
        ``||A||_F`` of the original tensor, if known.
    rank_capped
        Whether a rank cap bound (the error may exceed the requested eps).
    storage_error
        What a cast to a lower-precision storage dtype added (see :meth:`astype`).
    eps
        The tolerance that was requested.
    methods
        Factorisation used per TT-SVD step: ``"gram32"``/``"gram64"`` (Gram +
        full eigh), ``"gram32r"``/``"gram64r"`` (Gram + randomized subspace
        iteration), ``"rand32"``/``"rand64"`` (randomized range finder),
        ``"svd64"`` (exact SVD).

    Attributes
    ----------
    error : float or None
        ``||A - TT|| / ||A||`` for the cores as held before any storage cast.
        After :func:`tt_svd` it is exact (the root of the summed discarded
        energies; the left cores are orthonormal so nothing else contributes).
        After :meth:`round` it is an **upper bound**, ``e1 + e2 ||TT1|| / ||A||``
        by the triangle inequality (``e1`` the error before rounding, including
        any ``storage_error`` of the rounded TT, ``e2`` the exact rounding error
        relative to the rounded TT): the two error tensors are not orthogonal in
        general, so neither their Pythagorean sum ``sqrt(e1^2 + e2^2)`` nor any
        other cheap formula is exact; then ``error_exact`` is ``False``. Only a
        comparison with the dense original (``ttcore.metrics.relative_error``)
        gives the exact value then.
    rounding_error : float
        Exact ``||TT_before - TT_after|| / ||TT_before||`` of the last
        :meth:`round` (0 for a TT straight from :func:`tt_svd`).
    storage_error : float
        ``||TT_stored - TT|| / ||A||`` measured exactly (float64 TT inner
        products) when :meth:`astype` cast to a lower precision; 0 otherwise.
        The stored TT's error is at most ``error + storage_error``.
    """

    method = "tt"

    def __init__(
        self,
        cores: Sequence[np.ndarray],
        order: Sequence[int] | None = None,
        *,
        error: float | None = None,
        error_exact: bool = True,
        norm: float | None = None,
        rank_capped: bool = False,
        storage_error: float = 0.0,
        rounding_error: float = 0.0,
        eps: float | None = None,
        methods: Sequence[str] = (),
    ) -> None:
        cores = [np.asarray(c) for c in cores]
        if not cores:
            raise ValueError("a tensor train needs at least one core")
        for k, c in enumerate(cores):
            if c.ndim != 3:
                raise ValueError(f"core {k} must be 3-d (R_k, I_k, R_k+1), got shape {c.shape}")
            if not np.issubdtype(c.dtype, np.floating):
                raise ValueError(f"core {k} must be floating point, got {c.dtype}")
        if cores[0].shape[0] != 1 or cores[-1].shape[2] != 1:
            raise ValueError(
                f"boundary ranks must be 1, got {cores[0].shape[0]} and {cores[-1].shape[2]}")
        for k in range(len(cores) - 1):
            if cores[k].shape[2] != cores[k + 1].shape[0]:
                raise ValueError(
                    f"rank mismatch between core {k} {cores[k].shape} and core {k + 1} "
                    f"{cores[k + 1].shape}")
        dt = cores[0].dtype
        if any(c.dtype != dt for c in cores):
            raise ValueError(f"all cores must share one dtype, got {[str(c.dtype) for c in cores]}")
        self._order = check_order(order, len(cores))
        stored = []
        for c in cores:
            if c.flags.writeable or not c.flags.c_contiguous:
                c = np.array(c, order="C", copy=True)  # never alias the caller's arrays
                c.flags.writeable = False
            stored.append(c)
        self._cores = tuple(stored)
        shape = [0] * len(cores)
        for k, ax in enumerate(self._order):
            shape[ax] = int(cores[k].shape[1])
        self._shape = tuple(shape)
        self._pos = tuple(self._order.index(ax) for ax in range(len(cores)))
        self.error = None if error is None else float(error)
        self.error_exact = bool(error_exact)
        self.norm = None if norm is None else float(norm)
        self.rank_capped = bool(rank_capped)
        self.storage_error = float(storage_error)
        self.rounding_error = float(rounding_error)
        self.eps = None if eps is None else float(eps)
        self.methods = tuple(methods)
        self._work: tuple[np.ndarray, ...] | None = None
        self._left_cache: dict[int, np.ndarray] = {}
        self._right_cache: dict[int, np.ndarray] = {}
        self._fibre_cache: dict[tuple[int, int], np.ndarray] = {}
        self._regret: dict[int, float] = {}  # rent-or-buy bookkeeping of the caches
        self._plans: dict[tuple[int, int], tuple[int, tuple[int, int, bool]]] = {}

    # ---- description ----------------------------------------------------

    @property
    def shape(self) -> tuple[int, ...]:
        return self._shape

    @property
    def order(self) -> tuple[int, ...]:
        """Mode order: core ``k`` belongs to tensor axis ``order[k]``."""
        return self._order

    @property
    def cores(self) -> tuple[np.ndarray, ...]:
        """The stored cores (read-only), in TT order, shapes ``(R_k, I_k, R_{k+1})``."""
        return self._cores

    @property
    def ranks(self) -> tuple[int, ...]:
        """Bond ranks ``R_1 .. R_{N-1}`` (without the boundary ones), in TT order."""
        return tuple(int(c.shape[2]) for c in self._cores[:-1])

    @property
    def dtype(self) -> np.dtype:
        """Storage dtype of the cores."""
        return self._cores[0].dtype

    @property
    def n_params(self) -> int:
        return int(sum(c.size for c in self._cores))

    def __repr__(self) -> str:
        err = "?" if self.error is None else f"{self.error:.4g}"
        return (f"TensorTrain(shape={self.shape}, order={self.order}, ranks={self.ranks}, "
                f"dtype={self.dtype}, error={err})")

    # ---- accounting ----------------------------------------------------

    def ops_per_texel(self, colour_axis: int | None = 2, *,
                      convention: Literal["paper", "minimal"] = "paper") -> int:
        """Sums plus products to decode one texel with all its colours (seed paper, Sec. 3.2).

        The count follows the paper's vector-matrix chain: the row vector of the
        cores before the colour core (``(2 R_i - 1) R_{i+1}`` per product, ``R_i``
        products and ``R_i - 1`` sums for each of the ``R_{i+1}`` outputs), the
        column vector of the cores after it (the same count from the right), the
        colour core applied to the left vector once per colour
        (``C (2 R_k - 1) R_{k+1}``) and the final contraction with the right
        vector. ``convention="paper"`` counts that final step as a ``C x C``
        product, ``C^2 (2 R_{k+1} - 1)``, which reproduces every TT operation
        count of the paper's Table 1 exactly; ``"minimal"`` counts the ``C`` dot
        products actually needed, ``C (2 R_{k+1} - 1)``.

        Parameters
        ----------
        colour_axis
            Tensor axis holding the colours; ``None`` counts a single value
            (``sum (R_i - 1) R_{i+1}`` sums and ``sum R_i R_{i+1}`` products).
        convention
            ``"paper"`` or ``"minimal"`` (see above).
        """
        ranks = [c.shape[0] for c in self._cores] + [1]
        n_cores = len(self._cores)

        def chain(lo: int, hi: int) -> int:  # row vector from core lo through core hi-1
            return sum((2 * ranks[i] - 1) * ranks[i + 1] for i in range(lo + 1, hi))

        if colour_axis is None:
            return chain(0, n_cores)
        ax = self._check_axis(colour_axis)
        k = self._pos[ax]
        colours = self._cores[k].shape[1]
        left = chain(0, k)
        right = sum(ranks[i] * (2 * ranks[i + 1] - 1) for i in range(k + 1, n_cores - 1))
        middle = colours * (2 * ranks[k] - 1) * ranks[k + 1] if k > 0 else 0
        if k < n_cores - 1:
            final = (colours * colours if convention == "paper" else colours) \
                * (2 * ranks[k + 1] - 1)
        else:
            final = 0
        return int(left + right + middle + final)

    # ---- norms and inner products --------------------------------------

    def dot(self, other: TensorTrain) -> float:
        """Inner product ``<self, other>`` of two TTs of the same shape and order (float64)."""
        if other.shape != self.shape or other.order != self.order:
            raise ValueError(
                f"inner product needs equal shape and order, got {self.shape}/{self.order} "
                f"and {other.shape}/{other.order}")
        z = np.ones((1, 1))
        for g, h in zip(self._fcores, other._fcores, strict=True):
            w = np.tensordot(z, h.astype(np.float64), axes=(1, 0))  # (ra, n, sb)
            z = np.tensordot(g.astype(np.float64), w, axes=([0, 1], [0, 1]))  # (sa, sb)
        return float(z[0, 0])

    def frobenius_norm(self) -> float:
        """``||TT||_F`` computed from the cores (float64)."""
        return math.sqrt(max(0.0, self.dot(self)))

    # ---- rounding ------------------------------------------------------

    def round(self, eps: float | None = None, max_rank: int | None = None, *,
              budget: Budget = "adaptive",
              relative_to: Literal["self", "original"] = "self",
              progress: ProgressCallback | None = None) -> TensorTrain:
        """Recompress to a looser tolerance or lower rank cap, without the dense tensor.

        Orthogonalises right-to-left (QR), then truncates left-to-right with the
        same budget rules as :func:`tt_svd`, in float64. Ranks never increase.

        Parameters
        ----------
        eps
            Tolerance (default 0: only exact rank deficiency is removed).
            ``relative_to="self"``: ``||TT - TT_new|| <= eps ||TT||``.
            ``relative_to="original"``: the bound on the error against the
            original tensor, ``error + ||TT - TT_new|| / ||A|| <= eps`` (needs
            ``error`` and ``norm``; ``eps`` must not be below ``error``).
        max_rank
            Optional cap on every rank (``rank_capped`` is set when it binds).
        budget
            ``"adaptive"`` or ``"uniform"``, as in :func:`tt_svd`.
        relative_to
            What ``eps`` is measured against (see above).
        progress
            Optional progress callback (cancellable).

        Returns
        -------
        TensorTrain
            A new TT in the same dtype as the cores; see :attr:`error` for how the
            error composes (an upper bound afterwards).
        """
        cores, kwargs = round_train(self, eps, max_rank, budget, relative_to, progress)
        return TensorTrain(cores, self._order, **kwargs)

    # ---- storage -------------------------------------------------------

    def astype(self, dtype: DTypeLike) -> TensorTrain:
        """A copy with cores stored as ``dtype`` (float16, float32 or float64).

        For float16 the cores are first rescaled by powers of two (exact, the
        product of the scales is 1) so every core has about the same largest
        magnitude: a TT-SVD leaves the whole norm of the tensor in the last core
        (``~1e7`` for a full BTF), far beyond float16's 65504, while the
        orthonormal cores hold values below 1. ``storage_error`` of the copy is
        ``||TT_cast - TT|| / ||A||``, measured exactly with float64 inner
        products (relative to ``||TT||`` when ``norm`` is unknown).

        Raises
        ------
        ValueError
            For other dtypes, or if a balanced core still cannot be represented.
        """
        dt = np.dtype(dtype)
        if dt not in (np.dtype(np.float16), np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"storage dtype must be float16, float32 or float64, got {dt}")
        src = self._fcores
        if dt == np.float16:
            try:
                scaled = balance_powers_of_two(src, np.float16)
            except ValueError as exc:
                raise ValueError(f"TT cores {exc}") from None
            new = [c.astype(np.float16) for c in scaled]
        else:
            new = [c.astype(dt) for c in src]
        out = TensorTrain(new, self._order, error=self.error, error_exact=self.error_exact,
                          norm=self.norm, rank_capped=self.rank_capped,
                          storage_error=self.storage_error, rounding_error=self.rounding_error,
                          eps=self.eps, methods=self.methods)
        if dt.itemsize < self.dtype.itemsize:
            out.storage_error = self.storage_error + self._cast_error(
                out, TensorTrain.dot)  # type: ignore[arg-type]
        return out

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Metadata (shape, order, ranks, dtype, errors, norm) and arrays ``core_0..core_{N-1}``."""
        meta = self._meta("shape", "order", "ranks", "dtype", "error", "error_exact", "norm",
                          "rank_capped", "storage_error", "rounding_error", "eps", "methods")
        arrays = {f"core_{k}": c for k, c in enumerate(self._cores)}
        return meta, arrays

    @classmethod
    def from_arrays(cls, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
                    ) -> TensorTrain:
        """Rebuild from :meth:`to_arrays` output, checking every shape against ``meta``.

        Raises
        ------
        ValueError
            When a field is missing or a core's shape, dtype or values disagree with ``meta``.
        """
        try:
            shape = tuple(int(s) for s in meta["shape"])
            order = check_order(meta["order"], len(shape))
            ranks = tuple(int(r) for r in meta["ranks"])
            dtype = np.dtype(meta["dtype"])
        except KeyError as exc:
            raise ValueError(f"TT metadata lacks the field {exc.args[0]!r}") from None
        except TypeError as exc:
            raise ValueError(f"TT metadata malformed: {exc}") from None
        if meta.get("method", "tt") != "tt":
            raise ValueError(f"metadata is for method {meta.get('method')!r}, not 'tt'")
        n = len(shape)
        if len(ranks) != n - 1:
            raise ValueError(f"{n} modes need {n - 1} ranks, metadata has {len(ranks)}")
        full_ranks = (1,) + ranks + (1,)
        cores = []
        for k in range(n):
            name = f"core_{k}"
            if name not in arrays:
                raise ValueError(f"array {name!r} is missing")
            c = np.asarray(arrays[name])
            want = (full_ranks[k], shape[order[k]], full_ranks[k + 1])
            if c.shape != want:
                raise ValueError(f"{name} has shape {c.shape}, metadata implies {want}")
            if c.dtype != dtype:
                raise ValueError(f"{name} has dtype {c.dtype}, metadata says {dtype}")
            if not np.isfinite(c).all():
                raise ValueError(f"{name} holds NaN or Inf values")
            cores.append(c)
        extra = sorted(set(arrays) - {f"core_{k}" for k in range(n)})
        if extra:
            raise ValueError(f"unexpected arrays for a {n}-mode TT: {extra}")

        def opt(key: str) -> float | None:
            v = meta.get(key)
            return None if v is None else float(v)

        return cls(cores, order, error=opt("error"),
                   error_exact=bool(meta.get("error_exact", True)), norm=opt("norm"),
                   rank_capped=bool(meta.get("rank_capped", False)),
                   storage_error=float(meta.get("storage_error") or 0.0),
                   rounding_error=float(meta.get("rounding_error") or 0.0), eps=opt("eps"),
                   methods=tuple(meta.get("methods", ())))
