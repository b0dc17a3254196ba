"""The interface every compressed representation shares (TT, Tucker).

Conventions (all decompositions):

- Indices are always given in the tensor's own axis order (for a BTF:
  x, y, c, v, l), whatever mode order the decomposition was computed in.
- ``error`` is the relative error ``||A - A~|| / ||A||`` the algorithm
  achieved, computed exactly from the discarded energy (``None`` if unknown),
  for the factors as held in memory (float32/float64).
- ``nbytes(dtype)`` counts stored coefficients only, at ``dtype``.
- ``astype("float16")`` returns a copy rescaled so no coefficient over- or
  underflows float16, with ``storage_error`` measuring what the cast added.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from .._validate import InsufficientMemoryError, check_indices, check_memory
from ..linalg.norms import relative_difference

__all__ = ["Decomposition", "balance_powers_of_two", "distinct_rows", "pack_rows"]


def _floating(dtype: DTypeLike) -> np.dtype:
    """``dtype`` as a numpy dtype; a ``ValueError`` unless it is a floating-point type."""
    dt = np.dtype(dtype)
    if not np.issubdtype(dt, np.floating):
        raise ValueError(f"dtype must be a floating-point type, got {dt}")
    return dt


def balance_powers_of_two(arrays: Sequence[np.ndarray], dtype: DTypeLike = np.float16,
                          absorb: int = -1) -> list[np.ndarray]:
    """Rescale the factors of a multilinear product so they all fit a narrow float type.

    Every array is multiplied by a power of two chosen so that all largest
    magnitudes land near their geometric mean; the exponents sum to zero (the
    rounding remainder goes to ``arrays[absorb]``), so the represented tensor
    is unchanged exactly. Shared by the TT cores and the Tucker core/factors:
    a decomposition tends to put the whole norm of the data (``~1e7`` for a
    full BTF) into one array, far beyond float16's 65504, while the
    orthonormal ones hold values below 1.

    Parameters
    ----------
    arrays
        The arrays whose product (in any multilinear sense) is the tensor.
    dtype
        The storage type that must hold them.
    absorb
        Index of the array that takes the rounding remainder of the exponents.

    Returns
    -------
    list of numpy.ndarray
        Rescaled arrays, in the input dtype (cast them afterwards).

    Raises
    ------
    ValueError
        If ``dtype`` is not a floating-point type, or a balanced array still exceeds its
        largest finite value.
    """
    maxes = [float(np.max(np.abs(a))) if a.size else 0.0 for a in arrays]
    if not arrays or min(maxes) == 0.0:
        scaled = list(arrays)
    else:
        logs = [math.log2(m) for m in maxes]
        target = sum(logs) / len(logs)
        exps = [int(round(target - lg)) for lg in logs]
        exps[absorb] -= sum(exps)
        scaled = [np.ldexp(a, e) for a, e in zip(arrays, exps, strict=True)]
    limit = float(np.finfo(_floating(dtype)).max)
    top = max((float(np.max(np.abs(a))) for a in scaled if a.size), default=0.0)
    if top > limit:
        raise ValueError(f"cannot be stored as {np.dtype(dtype)}: a coefficient of magnitude "
                         f"{top:.3g} remains after balancing (limit {limit:.6g}); store float32")
    return scaled


class Decomposition(abc.ABC):
    """Abstract compressed tensor with random access and slice decoding."""

    #: Short method name used in files and reports ("tt", "tucker").
    method: str = ""
    #: The algorithm's relative error (set by every method's constructor; ``None`` unknown).
    error: float | None

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, ...]:
        """Shape of the represented tensor, in its own axis order."""

    @property
    @abc.abstractmethod
    def ranks(self) -> tuple[int, ...]:
        """Ranks of the decomposition (TT: bond ranks; Tucker: per-mode ranks)."""

    @property
    @abc.abstractmethod
    def n_params(self) -> int:
        """Number of stored coefficients."""

    @property
    def ndim(self) -> int:
        """Number of modes."""
        return len(self.shape)

    @property
    def size(self) -> int:
        """Number of values of the represented tensor."""
        return int(np.prod(self.shape, dtype=np.int64))

    @abc.abstractmethod
    def evaluate(self, indices: ArrayLike) -> np.ndarray:
        """Values at ``M`` multi-indices.

        Parameters
        ----------
        indices
            ``(M, N)`` integer array in the tensor's own axis order.

        Returns
        -------
        numpy.ndarray
            ``(M,)`` values.
        """

    @abc.abstractmethod
    def fibers(self, indices: ArrayLike, axis: int) -> np.ndarray:
        """Whole fibres along ``axis`` at ``M`` multi-indices (e.g. the 3 colours of M texels).

        Parameters
        ----------
        indices
            ``(M, N)`` integer array; the entry at ``axis`` is ignored.
        axis
            The axis that is kept whole.

        Returns
        -------
        numpy.ndarray
            ``(M, shape[axis])`` values.
        """

    def grouped_fibers(self, indices: ArrayLike, axis: int, by: Sequence[int]) -> np.ndarray:
        """:meth:`fibers` for a batch whose queries share indices on the axes ``by``.

        A renderer asks for many texels seen under a few hundred (view, light)
        pairs: ``by=(3, 4)`` says so, and a decoder may then contract what the
        queries of one group share once per distinct index combination instead
        of once per query. The values are those of :meth:`fibers` (to rounding),
        in the order of ``indices``.

        The base implementation is :meth:`fibers` itself (nothing shared is
        exploited); :class:`~ttcore.TensorTrain` (the cores of ``by`` and
        ``axis`` contracted once per group when they sit at one end of the
        train) and :class:`~ttcore.Tucker` (a trie over the grouped modes)
        override it.

        ``indices`` and ``axis`` are those of :meth:`fibers`, and so is the result;
        ``by`` names the axes (not ``axis``) whose indices many queries share.
        """
        return self.fibers(indices, axis)

    def prepare_grouped(self, axis: int, by: Sequence[int], max_bytes: int) -> None:
        """Get ready for many :meth:`grouped_fibers` batches with these ``axis`` and ``by``
        (a renderer's frames), spending at most ``max_bytes`` on what they reuse.

        The base implementation does nothing; :class:`~ttcore.TensorTrain` lets the cached
        product of its cores outside the grouped end grow to fit.
        """
        return None

    def _fibre_indices(self, indices: ArrayLike, axis: int) -> np.ndarray:
        """Validated ``(M, N)`` query indices with column ``axis`` (kept whole) set to 0."""
        if not 0 <= axis < self.ndim:
            raise ValueError(f"axis must be in 0..{self.ndim - 1}, got {axis}")
        idx = np.array(indices, copy=True)
        if idx.ndim == 1 and idx.shape[0] == self.ndim:
            idx = idx[None, :]
        if idx.ndim == 2 and idx.shape[1] == self.ndim:
            idx[:, axis] = 0
        return check_indices(idx, self.shape)

    @abc.abstractmethod
    def slice(self, fixed: Mapping[int, int]) -> np.ndarray:
        """Decode the sub-tensor with the axes in ``fixed`` held at given indices.

        Parameters
        ----------
        fixed
            ``{axis: index}``; for a BTF, ``{3: v, 4: l}`` gives the (x, y, c) image.

        Returns
        -------
        numpy.ndarray
            The remaining axes, in the tensor's own axis order.
        """

    @abc.abstractmethod
    def ops_per_texel(self, colour_axis: int = 2) -> int:
        """Floating-point operations (sums plus products) to decode one texel with all colours.

        Counted as the seed paper counts them.
        """

    @abc.abstractmethod
    def astype(self, dtype: DTypeLike) -> Decomposition:
        """A copy with coefficients stored as ``dtype`` (float16 storage is range-balanced)."""

    @abc.abstractmethod
    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Everything needed to rebuild this object: JSON-able metadata and named arrays."""

    @classmethod
    @abc.abstractmethod
    def from_arrays(
        cls, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
    ) -> Decomposition:
        """Rebuild from :meth:`to_arrays` output, checking every shape against ``meta``."""

    # ---- shared, concrete -------------------------------------------------

    def _meta(self, *fields: str) -> dict[str, Any]:
        """``method`` and the named attributes as JSON-able values (sequences as lists, dtypes
        as strings), for :meth:`to_arrays`."""
        out: dict[str, Any] = {"method": self.method}
        for name in fields:
            v = getattr(self, name)
            out[name] = list(v) if isinstance(v, (tuple, list)) else \
                str(v) if isinstance(v, np.dtype) else v
        return out

    def _check_fixed(self, fixed: Mapping[int, int]) -> dict[int, int]:
        """:meth:`slice`'s ``fixed`` as ``{axis: index}`` integers, checked against the shape.

        Raises
        ------
        ValueError
            For an axis out of range.
        IndexError
            For an index out of range.
        """
        out = {int(ax): int(i) for ax, i in dict(fixed).items()}
        for ax, i in out.items():
            if not 0 <= ax < self.ndim:
                raise ValueError(f"axis {ax} out of range for a {self.ndim}-mode tensor")
            if not 0 <= i < self.shape[ax]:
                raise IndexError(f"index {i} out of range for axis {ax} of size "
                                 f"{self.shape[ax]}")
        return out

    #: ``dtype`` for :meth:`astype`; a ``ValueError`` unless it is a floating-point type.
    _float_dtype = staticmethod(_floating)

    def _carry_storage_error(self, cast: Decomposition, narrower: bool,
                             inner: Callable[[Decomposition, Decomposition], float]) -> None:
        """Give ``cast`` (a copy made by :meth:`astype`) this object's ``storage_error``, plus
        what the cast added when it stores fewer bits (``narrower``)."""
        err = float(getattr(self, "storage_error", 0.0) or 0.0)
        if narrower:
            err += self._cast_error(cast, inner)
        cast.storage_error = err  # type: ignore[attr-defined]

    def _cast_error(self, cast: Decomposition,
                    inner: Callable[[Decomposition, Decomposition], float]) -> float:
        """``||cast - self|| / ||A||`` (``||self||`` when ``norm`` is unknown), measured with
        the float64 inner products ``inner``: what a cast to a storage dtype added."""
        self_sq = inner(self, self)
        norm = getattr(self, "norm", None)
        ref = norm if norm else math.sqrt(max(0.0, self_sq))
        return relative_difference(self_sq, inner(self, cast), inner(cast, cast), ref)


    def full(self, max_bytes: int | None = None) -> np.ndarray:
        """Decode the whole tensor.

        Parameters
        ----------
        max_bytes
            Refuse when the result would exceed this many bytes (default: what
            the machine has available).

        Raises
        ------
        InsufficientMemoryError
            When the dense tensor would not fit.
        """
        need = self.size * 4
        what = f"decoding the full {self.shape} tensor"
        if max_bytes is not None and need > max_bytes:
            raise InsufficientMemoryError(
                f"{what} needs {need / 2**30:.2f} GiB, more than the {max_bytes / 2**30:.2f} "
                "GiB allowed; decode a slice instead"
            )
        check_memory(need, what)
        return self.slice({})

    def nbytes(self, dtype: DTypeLike = np.float16) -> int:
        """Bytes of the stored coefficients at ``dtype`` (default: 16-bit floats, as the paper)."""
        return int(self.n_params) * np.dtype(dtype).itemsize

    def compression_ratio(self, dtype: DTypeLike = np.float16, raw_itemsize: int = 1) -> float:
        """Raw size (``raw_itemsize`` bytes a value, 1 for uint8) over the stored size."""
        return self.size * raw_itemsize / max(1, self.nbytes(dtype))


def pack_rows(cols: np.ndarray, dims: Sequence[int]) -> np.ndarray | None:
    """Each row of a small-valued ``(M, K)`` index array as one int64 (``cols[:, j] < dims[j]``),
    in lexicographic order of the rows; ``None`` when ``prod(dims)`` would overflow."""
    dims = [int(d) for d in dims]
    if math.prod(dims) >= 2**62:
        return None
    packed = np.zeros(cols.shape[0], dtype=np.int64)
    for j, d in enumerate(dims):
        packed *= d
        packed += cols[:, j]
    return packed


def distinct_rows(cols: np.ndarray, dims: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of a small-valued ``(M, K)`` index array and each row's group.

    Like ``np.unique(cols, axis=0, return_inverse=True)``, but the rows are first
    packed into one int64 (``cols[:, j] < dims[j]``), so the sort is a plain integer
    sort rather than numpy's row-wise comparison sort (about 20x faster for the
    hundred thousand (view, light) pairs of a rendered frame).

    Returns
    -------
    (keys, inverse)
        ``(G, K)`` distinct rows in lexicographic order and the ``(M,)`` group of each row.
    """
    dims = [int(d) for d in dims]
    packed = pack_rows(cols, dims)
    if packed is None:
        keys, inverse = np.unique(cols, axis=0, return_inverse=True)
        return keys, inverse.reshape(-1)
    uniq, inverse = np.unique(packed, return_inverse=True)
    keys = np.empty((uniq.size, len(dims)), dtype=cols.dtype)
    for j in range(len(dims) - 1, -1, -1):
        uniq, keys[:, j] = np.divmod(uniq, dims[j])
    return keys, inverse.reshape(-1)
