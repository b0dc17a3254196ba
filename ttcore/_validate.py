"""Input checks shared by the decompositions and the codec.

Every check raises an exception whose message names the broken invariant and
the value seen, so a user can act on it.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "InsufficientMemoryError",
    "ToleranceWarning",
    "available_memory",
    "check_array",
    "check_eps",
    "check_indices",
    "check_memory",
    "check_order",
    "format_bytes",
    "memory_limit",
]

log = logging.getLogger(__name__)


class InsufficientMemoryError(MemoryError):
    """A job was refused up front because its working set would not fit in memory."""


class ToleranceWarning(UserWarning):
    """A result was returned that does not meet the requested tolerance (e.g. a rank cap bound).

    The result's ``error`` still states the achieved relative error exactly.
    """


def available_memory() -> int | None:
    """Bytes of memory the operating system reports as available, or ``None`` if it cannot say.

    Uses psutil (``virtual_memory().available``: Linux's ``MemAvailable``, the
    free plus reclaimable pages on macOS and the BSDs, ``ullAvailPhys`` on
    Windows).

    Returns
    -------
    int or None
        Available bytes; ``None`` when the probe does not work on this system.
    """
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except Exception as exc:  # noqa: BLE001 - any failure means "cannot know"
        log.debug("no memory probe on this system (%s: %s)", type(exc).__name__, exc)
        return None


def memory_limit(fraction: float = 0.9) -> int | None:
    """Bytes a job may use: ``fraction`` of the available memory, capped by ``TTBTF_MAX_BYTES``.

    Returns
    -------
    int or None
        ``None`` when neither the system nor ``TTBTF_MAX_BYTES`` gives a limit.

    Raises
    ------
    ValueError
        If ``TTBTF_MAX_BYTES`` is set but not a non-negative number of bytes.
    """
    avail = available_memory()
    limit = None if avail is None else int(avail * fraction)
    env = os.environ.get("TTBTF_MAX_BYTES")
    if env:
        try:
            cap = float(env)
        except ValueError:
            cap = math.nan
        if not (math.isfinite(cap) and cap >= 0):
            raise ValueError(f"TTBTF_MAX_BYTES must be a number of bytes, got {env!r}")
        limit = int(cap) if limit is None else min(limit, int(cap))
    return limit


_warned_unknown = False


def check_memory(nbytes: int, what: str, fraction: float = 0.9) -> None:
    """Refuse a job whose estimated working set exceeds the available memory.

    When the system cannot tell its available memory (and ``TTBTF_MAX_BYTES``
    is not set) nothing is refused and a warning says so, once per process.

    Parameters
    ----------
    nbytes
        Estimated bytes the job will allocate.
    what
        Description of the job, used in the message.
    fraction
        Part of the available memory the job may use.

    Raises
    ------
    InsufficientMemoryError
        If ``nbytes`` exceeds ``fraction`` times the available memory, or the
        ``TTBTF_MAX_BYTES`` environment variable when that is set and lower.
    """
    global _warned_unknown
    limit = memory_limit(fraction)
    if limit is None:
        if not _warned_unknown:
            _warned_unknown = True
            log.warning("cannot tell how much memory is available on this system, so jobs are "
                        "not checked against it; set TTBTF_MAX_BYTES to a limit in bytes")
        return
    if nbytes > limit:
        raise InsufficientMemoryError(
            f"{what} needs about {format_bytes(nbytes)} but only {format_bytes(limit)} may be "
            "used; work on a crop or a down-sampled copy, decode a slice instead of the whole "
            "tensor, or free memory"
        )


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human-readable string (``"1.25 GiB"``, ``"300 kiB"``)."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def check_array(array: ArrayLike, name: str = "array") -> np.ndarray:
    """Return ``array`` as an ndarray of at least one dimension with finite, non-empty data.

    Parameters
    ----------
    array
        Any array-like of real numbers.
    name
        Name used in error messages.

    Returns
    -------
    numpy.ndarray
        The input (not copied when it already is an ndarray).

    Raises
    ------
    ValueError
        If the array is 0-d, empty, not real-valued, or holds NaN or Inf.
    """
    a = np.asarray(array)
    if a.ndim == 0:
        raise ValueError(f"{name} must have at least one dimension, got a 0-d array")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape}); every mode needs size >= 1")
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)
            or a.dtype == np.bool_):
        raise ValueError(f"{name} must hold real numbers, got dtype {a.dtype}")
    if np.issubdtype(a.dtype, np.floating):
        bad = _count_nonfinite(a)
        if bad:
            raise ValueError(
                f"{name} holds {bad} NaN or Inf values (of {a.size}); "
                "replace or mask them before compressing"
            )
    return a


def _count_nonfinite(a: np.ndarray, chunk: int = 1 << 24) -> int:
    """Count non-finite values in chunks so a huge array needs no full-size temporary."""
    flat = a.reshape(-1) if a.flags.c_contiguous else a.ravel(order="K")
    total = 0
    for start in range(0, flat.size, chunk):
        part = flat[start:start + chunk]
        if not np.isfinite(part).all():
            total += int(np.count_nonzero(~np.isfinite(part)))
    return total


def check_eps(eps: float, name: str = "eps") -> float:
    """Check a relative tolerance lies in [0, 1).

    Raises
    ------
    ValueError
        If ``eps`` is not a finite number in [0, 1).
    """
    try:
        value = float(eps)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in [0, 1), got {eps!r}") from None
    if not (0.0 <= value < 1.0):
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    return value


def check_order(order: Sequence[int] | None, ndim: int) -> tuple[int, ...]:
    """Check a mode order is a permutation of ``range(ndim)``; ``None`` means identity.

    Raises
    ------
    ValueError
        If ``order`` is not a permutation of the tensor's axes.
    """
    if order is None:
        return tuple(range(ndim))
    try:
        perm = tuple(int(k) for k in order)
    except (TypeError, ValueError):
        raise ValueError(f"order must be a sequence of axis numbers, got {order!r}") from None
    if sorted(perm) != list(range(ndim)):
        raise ValueError(
            f"order must be a permutation of 0..{ndim - 1} (one entry per axis), got {perm}"
        )
    return perm


def _any_out_of_range(idx: NDArray[np.intp], shape: Sequence[int]) -> bool:
    """Whether some column ``j`` of ``idx`` holds a value outside ``0..shape[j]-1``.

    One unsigned comparison per column: seen as unsigned, a negative index is larger
    than any mode size, so each column's largest unsigned value decides (a column at a
    time, since a comparison broadcast along rows of length N runs N-wide inner loops).
    """
    as_unsigned = idx.view(np.uintp)
    return any(int(as_unsigned[:, j].max()) >= int(n) for j, n in enumerate(shape))


def check_indices(indices: ArrayLike, shape: Sequence[int]) -> NDArray[np.intp]:
    """Check an ``(M, N)`` array of multi-indices against ``shape``.

    Negative indices are not accepted (they are almost always a bug in texel
    addressing). A single multi-index of length N is accepted as ``M = 1``.

    Returns
    -------
    numpy.ndarray
        ``(M, N)`` array of dtype ``intp``.

    Raises
    ------
    ValueError
        If the array is not ``(M, N)`` or not integral.
    IndexError
        If an index is negative or not below its mode size (the first offender is named).
    """
    idx = np.asarray(indices)
    n = len(shape)
    if idx.ndim == 1 and idx.shape[0] == n:
        idx = idx[None, :]
    if idx.ndim != 2 or idx.shape[1] != n:
        raise ValueError(f"indices must have shape (M, {n}), got {idx.shape}")
    if idx.size and not np.issubdtype(idx.dtype, np.integer):
        if not np.issubdtype(idx.dtype, np.floating) or not np.all(idx == np.round(idx)):
            raise ValueError(f"indices must be integers, got dtype {idx.dtype}")
    idx = idx.astype(np.intp, copy=False)
    if idx.size and _any_out_of_range(idx, shape):
        upper = np.asarray(shape, dtype=np.intp)
        bad = (idx < 0) | (idx >= upper)
        if bad.any():
            row, axis = np.argwhere(bad)[0]
            raise IndexError(
                f"index {int(idx[row, axis])} out of range for axis {int(axis)} of size "
                f"{int(upper[axis])} (row {int(row)} of the query)"
            )
    return idx
