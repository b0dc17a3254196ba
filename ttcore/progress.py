"""Progress reporting and cooperative cancellation, without any GUI library.

Long-running ttcore functions accept ``progress``, a callable
``progress(fraction, message)`` with ``fraction`` in [0, 1]. The callback may
stop the job by returning ``False`` or by raising :class:`Cancelled`; the job
then raises :class:`Cancelled` and leaves nothing half-built (no partial
result object, no partial file).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

__all__ = ["Cancelled", "ProgressCallback", "report", "scaled"]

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
