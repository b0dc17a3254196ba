"""The window's work that is not a view: opening datasets, compression and save jobs.

:class:`Controller` owns the open :class:`~ttbtf_app.session.Dataset` and the two job
queues (compression/saving, and opening - which never waits for a compression). It
reports through signals; the views never reach into it except to read ``dataset``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from qtpy.QtCore import QObject, Signal

from .. import session as ses
from ..session import Dataset, JobSpec, Result
from .jobs import DONE, FAILED, Job, JobManager
from .settings import Settings

__all__ = ["Controller"]

log = logging.getLogger(__name__)


class Controller(QObject):
    """Opens datasets and runs jobs in the background.

    Signals
    -------
    dataset_set(Dataset)
        A new dataset replaces the open one (the views reset).
    results_added(list)
        New :class:`~ttbtf_app.session.Result` objects (from a job or a file).
    opened()
        An open finished (after ``dataset_set`` / ``results_added``).
    recent_changed()
        The recent-files list changed.
    message(str, int)
        A status-bar message and how long to show it (ms; 0: until replaced).
    failed(str, str, bool)
        (title, message, whether to show a dialog).
    """

    dataset_set = Signal(object)
    results_added = Signal(list)
    opened = Signal()
    recent_changed = Signal()
    message = Signal(str, int)
    failed = Signal(str, str, bool)

    def __init__(self, settings: Settings, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.settings = settings
        self.dataset: Dataset | None = None
        self.closed = False
        self.jobs = JobManager(max_parallel=1, parent=self)
        self.jobs.finished.connect(self._job_finished)
        self.loader = JobManager(max_parallel=1, parent=self)  # opening never waits for jobs
        self.loader.finished.connect(self._load_finished)

    # ---- opening ------------------------------------------------------------------------
    def open_default(self, size: int) -> Job:
        return self._open(f"Default material ({size} x {size})", "Cannot open the default "
                          "material", lambda progress: (ses.default_dataset(size, progress), []))

    def open_synthetic(self, name: str, size: int) -> Job:
        return self._open(f"Synthetic '{name}' ({size} x {size})", f"Cannot generate '{name}'",
                          lambda progress: (ses.synthetic_dataset(name, size, progress), []))

    def open_path(self, path: str | os.PathLike[str]) -> Job:
        """Open a BTF or compressed file in the background; errors are reported."""
        path = os.fspath(path)
        self.settings.remember_folder(path)
        return self._open(f"Open {Path(path).name}", "Cannot open file",
                          lambda progress: ses.open_path(path, progress), path)

    def _open(self, title: str, error_title: str, fn: Callable[..., Any],
              path: str | None = None) -> Job:
        self.loader.cancel_all()  # the newest open wins
        self.message.emit(f"{title}...", 0)
        job = self.loader.submit(title, fn, kind="load")
        job.error_title, job.path = error_title, path
        return job

    def _load_finished(self, job: Job) -> None:
        if self.closed:
            return
        if job.state == DONE:
            self._loaded(job.value, job.path)
        elif job.state == FAILED:
            where = f"{job.path}\n\n" if job.path else ""
            self.failed.emit(job.error_title, f"{where}{job.error}", True)

    def _loaded(self, value: tuple[Dataset, list[Result]], path: str | None = None) -> None:
        ds, results = value
        if path is not None:
            self.settings.add_recent(path)
            self.recent_changed.emit()
        keep = (results and self.dataset is not None and self.dataset.btf is not None
                and tuple(self.dataset.shape) == tuple(ds.shape))
        if not keep:
            self.set_dataset(ds)
        if results:
            self.results_added.emit(results)
        self.message.emit(f"Opened {path or ds.name}", 5000)
        self.opened.emit()

    def set_dataset(self, ds: Dataset) -> None:
        self.dataset = ds
        self.dataset_set.emit(ds)

    # ---- jobs ---------------------------------------------------------------------------
    def run(self, specs: list[JobSpec]) -> list[Job]:
        """Queue compression jobs on the open dataset's original.

        A spec the same as a job still queued or running on this dataset is skipped (its
        :meth:`~ttbtf_app.session.JobSpec.describe` names the order only for an
        order-sensitive method, so a new order with Tucker ticked does not queue the same
        Tucker again); the status bar says so.
        """
        if self.dataset is None or self.dataset.btf is None:
            self.failed.emit("Nothing to compress", "Open a BTF first (a compressed file has "
                             "no original to compress).", True)
            return []
        btf = self.dataset.btf
        busy = {j.spec_key for j in self.jobs.active()
                if j.context is self.dataset}
        out, skipped = [], []
        for spec in specs:
            key = (spec.describe(), spec.storage)
            if key in busy:
                skipped.append(spec.describe())
                continue
            busy.add(key)
            job = self.jobs.submit(spec.describe(),
                                   partial(ses.run_job, btf, spec))
            job.context = self.dataset
            job.spec_key = key
            out.append(job)
        note = (f"; not again: {', '.join(skipped)} (the same job is queued or running)"
                if skipped else "")
        self.message.emit(f"Queued {len(out)} job(s){note}", 8000 if skipped else 3000)
        return out

    def save(self, path: str, compressed: Any) -> Job:
        """Save ``compressed`` as ``path`` (.ttbtf, atomic) in a job with progress."""

        def save(progress: Any) -> str:
            from ttcore import format as tformat

            tformat.save(path, compressed, progress=progress)
            return path

        return self.jobs.submit(f"Save {Path(path).name}", save, kind="save")

    def _job_finished(self, job: Job) -> None:
        if self.closed:
            return
        if job.state == DONE and job.kind == "compress" and job.context is not self.dataset:
            self.message.emit(f"Finished: {job.title} (for a dataset no longer open: result "
                              "dropped)", 8000)
        elif job.state == DONE and job.kind == "compress":
            self.results_added.emit(job.value)
            note = f" ({job.warnings[-1]})" if job.warnings else ""
            self.message.emit(f"Finished: {job.title}{note}", 8000)
        elif job.state == DONE and job.kind == "save":
            self.message.emit(f"Saved {job.value}", 5000)
            self.settings.add_recent(str(job.value))
            self.recent_changed.emit()
        elif job.state == FAILED:
            self.failed.emit(f"Job failed: {job.title}", str(job.error), False)
        else:
            self.message.emit(f"Cancelled: {job.title}", 5000)

    def active(self) -> list[Job]:
        return self.jobs.active() + self.loader.active()

    def shutdown(self, wait_ms: int) -> None:
        """Cancel every job and wait for the workers (at most ``wait_ms``)."""
        self.closed = True
        self.loader.cancel_all()
        self.jobs.cancel_all()
        if not self.jobs.wait(wait_ms):
            log.warning("workers still running after %d ms; closing anyway", wait_ms)
