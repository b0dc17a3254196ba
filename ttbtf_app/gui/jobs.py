"""Background jobs: superqt generator workers with progress, ETA, cancellation and a queue.

ttcore reports progress through a callback ``progress(fraction, message)`` and stops
when the callback returns False. A job runs such a function in a superqt
``GeneratorWorker`` (a QRunnable of the global thread pool): the generator yields at its
start and end (cancellation points of the worker loop) and the callback in between both
forwards progress as the worker's ``yielded`` signal and answers False once the user
cancelled, so ttcore raises ``Cancelled`` and leaves nothing behind.
"""

from __future__ import annotations

import logging
import re
import time
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass
from functools import partial
from typing import Any

from qtpy.QtCore import QObject, QThreadPool, Signal
from superqt.utils import GeneratorWorker, WorkerBase, create_worker
from tqdm.std import EMA

from ttcore import Cancelled

__all__ = ["Job", "JobManager", "LatestTask"]

log = logging.getLogger(__name__)

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
#: ttcore's own estimate at the end of a message ("(ETA 32s)"): the job keeps one estimate.
_TTCORE_ETA = re.compile(r"\s*\(ETA [^)]*\)\s*$")
#: tqdm's default smoothing of the measured rate.
SMOOTHING = 0.3


@dataclass
class _Box:
    worker: GeneratorWorker | None = None


def _generator(fn: Callable[[Callable[[float, str], bool]], Any], box: _Box
               ) -> Generator[tuple[float, str], None, Any]:
    def progress(fraction: float, message: str) -> bool:
        w = box.worker
        if w is None or w.abort_requested:
            return False
        w.yielded.emit((float(fraction), str(message)))
        return True

    yield (0.0, "started")
    value = fn(progress)
    yield (1.0, "finishing")  # a cancel that arrived meanwhile still drops the result
    return value


class Job(QObject):
    """One unit of background work, observable from the GUI thread.

    Signals
    -------
    changed()
        State, fraction or message changed.
    """

    changed = Signal()

    def __init__(self, title: str, fn: Callable[[Callable[[float, str], bool]], Any],
                 kind: str = "compress", parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.title = title
        self.kind = kind
        self.fn = fn
        self.state = QUEUED
        self.fraction = 0.0
        self.message = "queued"
        self.error: BaseException | None = None
        self.value: Any = None
        self.started_at: float | None = None
        self.finished_at: float | None = None
        self.cancel_requested = False
        self.worker: GeneratorWorker | None = None
        self.error_title = "Job failed"  # what the window says when it fails
        self.path: str | None = None  # the file the job reads or writes, if any
        self.context: Any = None  # what the job was started for (the window's dataset)
        self.spec_key: Any = None  # what makes two jobs the same (a compression's settings)
        self.warnings: list[str] = []  # warnings the work raised, shown with the job
        self._rate_n, self._rate_t = EMA(SMOOTHING), EMA(SMOOTHING)  # as tqdm smooths
        self._last: tuple[float, float] | None = None  # (fraction, time) of the last report
        self._left: float | None = None  # seconds left at the last report

    @property
    def active(self) -> bool:
        return self.state in (QUEUED, RUNNING)

    @property
    def elapsed(self) -> float:
        if self.started_at is None:
            return 0.0
        return (self.finished_at or time.perf_counter()) - self.started_at

    @property
    def cancelling(self) -> bool:
        """Cancel was asked and the work has not stopped yet."""
        return self.cancel_requested and self.state == RUNNING

    def eta(self) -> float | None:
        """Seconds left, tqdm-style: the rate of progress smoothed over the reports (an
        exponential moving average of fraction and time steps), counted down between
        reports. None until two reports measured a rate, or when not running."""
        if self.state != RUNNING or self._left is None or self._last is None:
            return None
        return max(0.0, self._left - (time.perf_counter() - self._last[1]))

    def _measure(self, fraction: float) -> None:
        now = time.perf_counter()
        if self._last is not None and fraction > self._last[0]:
            rate = self._rate_n(fraction - self._last[0]) / self._rate_t(now - self._last[1])
            self._left = (1.0 - fraction) / rate if rate > 0 else None
        if self._last is None or fraction > self._last[0]:
            self._last = (fraction, now)

    def cancel(self) -> None:
        """Ask the job to stop; a queued job is dropped at once."""
        if not self.active:
            return
        self.cancel_requested = True
        if self.worker is not None:
            self.worker.quit()
            self.message = "cancelling..."
        self.changed.emit()

    # slots (run on the GUI thread: Job is a QObject living there)
    def _on_yielded(self, value: tuple[float, str]) -> None:
        fraction, message = value
        if not self.cancel_requested:  # "cancelling..." stays until the work stops
            self.message = _TTCORE_ETA.sub("", message)
        self._measure(fraction)
        self.fraction = fraction
        self.changed.emit()

    def _on_returned(self, value: Any) -> None:
        self.value = value

    def _on_errored(self, exc: BaseException) -> None:
        self.error = exc

    def _on_warned(self, args: tuple[Any, ...]) -> None:
        message, category = args[0], args[1]
        self.warnings.append(f"{getattr(category, '__name__', 'Warning')}: {message}")
        log.warning("job %r: %s", self.title, self.warnings[-1])
        self.changed.emit()


class JobManager(QObject):
    """A queue of jobs run ``max_parallel`` at a time.

    Signals
    -------
    added(Job), finished(Job)
        A job was submitted / reached a final state (done, failed or cancelled).
    """

    added = Signal(object)
    finished = Signal(object)

    def __init__(self, max_parallel: int = 1, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.max_parallel = max_parallel
        self.jobs: list[Job] = []
        self._queue: deque[Job] = deque()

    def submit(self, title: str, fn: Callable[[Callable[[float, str], bool]], Any],
               kind: str = "compress") -> Job:
        """Queue ``fn(progress)``; it starts when a slot is free."""
        job = Job(title, fn, kind, parent=self)
        self.jobs.append(job)
        self._queue.append(job)
        self.added.emit(job)
        self._pump()
        return job

    def running(self) -> list[Job]:
        return [j for j in self.jobs if j.state == RUNNING]

    def active(self) -> list[Job]:
        return [j for j in self.jobs if j.active]

    def cancel(self, job: Job) -> None:
        if job.state == QUEUED:
            self._queue.remove(job)
            job.cancel_requested = True
            self._finish(job, CANCELLED)
        else:
            job.cancel()

    def cancel_all(self) -> None:
        for job in list(self._queue):
            self.cancel(job)
        for job in self.running():
            job.cancel()

    def clear_finished(self) -> None:
        self.jobs = [j for j in self.jobs if j.active]

    def wait(self, msecs: int) -> bool:
        """Block until every started worker returned (at most ``msecs``); True if all did."""
        return wait_for_workers(msecs)

    # ---- internals ---------------------------------------------------------------------
    def _pump(self) -> None:
        while self._queue and len(self.running()) < self.max_parallel:
            job = self._queue.popleft()
            self._start(job)

    def _start(self, job: Job) -> None:
        box = _Box()
        worker = create_worker(_generator, job.fn, box, _start_thread=False,
                               _ignore_errors=True)
        box.worker = worker
        job.worker = worker
        worker.yielded.connect(job._on_yielded)
        worker.returned.connect(job._on_returned)
        worker.errored.connect(job._on_errored)
        worker.warned.connect(job._on_warned)
        worker.finished.connect(partial(self._on_worker_finished, job))
        job.state, job.message, job.started_at = RUNNING, "starting", time.perf_counter()
        job._last = (0.0, job.started_at)
        job.changed.emit()
        worker.start()

    def _on_worker_finished(self, job: Job) -> None:
        job.worker = None
        if job.cancel_requested or isinstance(job.error, Cancelled):
            state = CANCELLED
            job.value = None
        elif job.error is not None:
            state = FAILED
            log.warning("job %r failed: %s", job.title, job.error)
        else:
            state = DONE
        self._finish(job, state)
        self._pump()

    def _finish(self, job: Job, state: str) -> None:
        job.state = state
        job.finished_at = time.perf_counter()
        if state == DONE:
            job.fraction, job.message = 1.0, f"done in {format_seconds(job.elapsed)}"
        elif state == CANCELLED:
            job.message = ("cancelled" if job.started_at is None
                           else f"cancelled after {format_seconds(job.elapsed)}")
        else:
            job.message = f"failed after {format_seconds(job.elapsed)}: {job.error}"
        job.changed.emit()
        self.finished.emit(job)


class LatestTask(QObject):
    """View work that follows the user: one worker at a time, the newest request wins.

    ``request(fn, on_done)`` runs ``fn(stale)`` in the thread pool, where ``stale()``
    turns True once a newer request was made or the task was cancelled (``fn`` may then
    raise ``ttcore.Cancelled`` to stop early). With ``progress=True``, ``fn`` gets a
    ttcore progress callback instead: it forwards ``(fraction, message)`` as the
    :attr:`progress` signal and answers False once the request is stale, so ttcore
    stops. While one request runs, new ones replace each other as the one pending; when
    the running one ends, a superseded result is dropped and the pending one starts. So
    a drag of the camera or a burst of clicks never queues work: at most one runs and
    one waits.

    Signals
    -------
    started()
        A request began to run (a newer picture is on its way).
    progress(float, str)
        Progress of the running request (``progress=True`` only).
    done(object)
        The latest request's value, after ``on_done`` ran.
    dropped()
        A superseded or cancelled request was discarded.
    failed(str)
        The latest request raised.
    """

    started = Signal()
    progress = Signal(float, str)
    done = Signal(object)
    dropped = Signal()
    failed = Signal(str)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._token = 0
        self._running: Any = None
        self._pending: tuple[int, Callable[..., Any], Callable[[Any], None], bool] | None = None
        self.dropped_count = 0

    @property
    def busy(self) -> bool:
        """A request is running or waiting."""
        return self._running is not None or self._pending is not None

    def request(self, fn: Callable[[Any], Any], on_done: Callable[[Any], None],
                progress: bool = False) -> None:
        self._token += 1
        job = (self._token, fn, on_done, progress)
        if self._running is not None:
            self._pending = job
        else:
            self._start(job)

    def cancel(self) -> None:
        """Drop the pending request and mark the running one stale."""
        self._pending = None
        self._token += 1

    def _start(self, job: tuple[int, Callable[..., Any], Callable[[Any], None], bool]) -> None:
        token, fn, on_done, with_progress = job

        def stale() -> bool:
            return self._token != token

        def report(fraction: float, message: str) -> bool:
            if stale():
                return False
            self.progress.emit(float(fraction), str(message))
            return True

        worker = create_worker(fn, report if with_progress else stale, _start_thread=False,
                               _ignore_errors=True)
        self._running = worker
        worker.returned.connect(lambda v: self._returned(token, v, on_done))
        worker.errored.connect(lambda e: self._errored(token, e))
        worker.finished.connect(self._finished)
        worker.start()
        self.started.emit()

    def _returned(self, token: int, value: Any, on_done: Callable[[Any], None]) -> None:
        if token == self._token:
            on_done(value)
            self.done.emit(value)
        else:
            self.dropped_count += 1
            self.dropped.emit()

    def _errored(self, token: int, exc: BaseException) -> None:
        if token != self._token or isinstance(exc, Cancelled):
            self.dropped_count += 1
            self.dropped.emit()
            return
        log.warning("view work failed: %s", exc)
        self.failed.emit(str(exc) or type(exc).__name__)

    def _finished(self) -> None:
        self._running = None
        if self._pending is not None:
            job, self._pending = self._pending, None
            self._start(job)


def format_seconds(seconds: float) -> str:
    """``"4.2 s"`` under a minute, else tqdm's ``"01:15"`` (``"1:02:03"`` past an hour)."""
    from tqdm import tqdm

    return f"{seconds:.1f} s" if seconds < 60 else tqdm.format_interval(seconds)


def wait_for_workers(msecs: int) -> bool:
    """Wait for every superqt worker of the global pool (at most ``msecs``)."""
    return bool(QThreadPool.globalInstance().waitForDone(msecs))


def live_workers() -> int:
    """superqt workers started and not finished (for leak checks)."""
    return len(WorkerBase._worker_set)
