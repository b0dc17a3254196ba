"""Progress reporting and cooperative cancellation, without any GUI library.

Long-running ttcore functions accept ``progress``, a callable
``progress(fraction, message)`` with ``fraction`` in [0, 1]. The callback may
stop the job by returning ``False`` or by raising :class:`Cancelled`; the job
then raises :class:`Cancelled` and leaves nothing half-built (no partial
result object, no partial file).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

__all__ = ["Cancelled", "ProgressCallback", "eta_text", "report", "scaled", "with_eta"]

log = logging.getLogger(__name__)

ProgressCallback = Callable[[float, str], object]
"""``progress(fraction, message)``; return ``False`` (or raise :class:`Cancelled`) to stop."""


class Cancelled(Exception):
    """Raised by a long-running job when its progress callback asked it to stop."""


def report(progress: ProgressCallback | None, fraction: float, message: str) -> None:
    """Call ``progress`` (if given) and raise :class:`Cancelled` when it asks to stop.

    Parameters
    ----------
    progress
        The user's callback, or ``None``.
    fraction
        Completed fraction of the job, clipped to [0, 1].
    message
        A short human-readable description of the current step.

    Raises
    ------
    Cancelled
        If the callback returned ``False`` or raised :class:`Cancelled`.
    """
    fraction = min(1.0, max(0.0, float(fraction)))
    log.debug("%5.1f%% %s", 100 * fraction, message)
    if progress is None:
        return
    if progress(fraction, message) is False:
        raise Cancelled(f"cancelled at {100 * fraction:.0f}% ({message})")


def scaled(
    progress: ProgressCallback | None, start: float, stop: float
) -> ProgressCallback | None:
    """Map a sub-job's [0, 1] progress onto ``[start, stop]`` of the parent's.

    Parameters
    ----------
    progress
        The parent's callback, or ``None`` (then ``None`` is returned).
    start, stop
        The part of the parent's range the sub-job covers.

    Returns
    -------
    ProgressCallback or None
        A callback that forwards to ``progress`` with the fraction rescaled.
    """
    if progress is None:
        return None
    span = stop - start

    def sub(fraction: float, message: str) -> object:
        return progress(start + span * min(1.0, max(0.0, fraction)), message)

    return sub


def eta_text(fraction: float, elapsed: float) -> str:
    """A short estimate of the time left, ``"ETA 1m05s"``, from the fraction done so far.

    Linear extrapolation of ``elapsed`` seconds over ``fraction``; ``"ETA ?"``
    until there is something to extrapolate from (less than 1% or 1 s done).
    """
    if fraction < 0.01 or elapsed < 1.0:
        return "ETA ?"
    if fraction >= 1.0:
        return "ETA 0s"
    left = int(round(elapsed * (1.0 - fraction) / fraction))
    if left >= 3600:
        return f"ETA {left // 3600}h{left % 3600 // 60:02d}m"
    if left >= 60:
        return f"ETA {left // 60}m{left % 60:02d}s"
    return f"ETA {left}s"


def with_eta(progress: ProgressCallback | None) -> ProgressCallback | None:
    """Wrap ``progress`` so every message ends with an ETA (time since this call).

    Callers only report fractions; the clock starts when the wrapper is made.
    Wrapping twice adds the ETA once (an already wrapped callback is returned).
    """
    if progress is None or getattr(progress, "_ttbtf_eta", False):
        return progress
    start = time.perf_counter()

    def timed(fraction: float, message: str) -> object:
        text = eta_text(fraction, time.perf_counter() - start)
        return progress(fraction, f"{message} ({text})")

    timed._ttbtf_eta = True  # type: ignore[attr-defined]
    return timed
