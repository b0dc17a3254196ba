"""Memory budgets and the plan of a streamed job, stated before any work."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from .._validate import InsufficientMemoryError, format_bytes, memory_limit

__all__ = ["BASELINE_BYTES", "BudgetError", "Plan", "default_budget", "parse_size"]

_UNITS = {"": 1, "B": 1, "K": 10**3, "KB": 10**3, "KIB": 2**10, "M": 10**6, "MB": 10**6,
          "MIB": 2**20, "G": 10**9, "GB": 10**9, "GIB": 2**30, "T": 10**12, "TB": 10**12,
          "TIB": 2**40}

#: Part of the memory the machine reports available that a job may plan for by default.
DEFAULT_FRACTION = 0.5
#: What the interpreter, numpy, zarr and the scheduler hold besides the planned arrays.
BASELINE_BYTES = 200 << 20
BASELINE_NOTE = (f"the budget covers the job's arrays; each process adds about "
                 f"{format_bytes(BASELINE_BYTES)} of interpreter and libraries")


class BudgetError(InsufficientMemoryError):
    """A streamed job cannot meet its memory budget; refused before any work.

    Attributes
    ----------
    plan
        The :class:`Plan` that did not fit.
    headline
        The cause in one line (what needs how much, the budget).
    details
        The numbers and the remedy, for the lines after it.
    shortfall
        The headline without the job: ``"needs at least ... but the budget is ..."``.
    """

    def __init__(self, message: str, plan: Plan, headline: str | None = None,
                 details: Sequence[str] = (), shortfall: str = "") -> None:
        super().__init__(message)
        self.plan = plan
        self.headline = message if headline is None else headline
        self.details = list(details)
        self.shortfall = shortfall


def parse_size(text: str | int | float) -> int:
    """``"6GB"``, ``"24MB"``, ``"512MiB"``, ``"1.5e9"`` or a number of bytes -> bytes.

    Raises
    ------
    ValueError
        For anything else (the message shows the accepted forms).
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
        unit = ""
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
        if m is None or m.group(2).upper() not in _UNITS:
            raise ValueError(f"memory size {text!r} not understood; write e.g. 6GB, 512MB, "
                             "2GiB or a number of bytes")
        value, unit = float(m.group(1)), m.group(2).upper()
    n = int(value * _UNITS[unit])
    if n <= 0 or not math.isfinite(value):
        raise ValueError(f"a memory budget must be positive, got {text!r}")
    return n


def default_budget() -> int:
    """Half of the memory the machine reports available (the probe of :mod:`ttcore._validate`),
    at most ``TTBTF_MAX_BYTES`` when that is set.

    Raises ``ValueError`` when the system cannot tell its available memory and
    ``TTBTF_MAX_BYTES`` is not set (the caller names a budget instead).
    """
    budget = memory_limit(DEFAULT_FRACTION)
    if budget is None:
        raise ValueError("this system does not report its available memory: give the budget "
                         "(--memory SIZE) or set TTBTF_MAX_BYTES")
    return budget


@dataclass
class Plan:
    """What a streamed job will do, worked out from the shapes and the budget before it starts.

    Attributes
    ----------
    what
        The job (``"streamed TT-SVD of ..."``).
    budget
        Bytes the job may hold (per process).
    passes
        Passes over the store (each reads every chunk once).
    bytes_read
        Decoded bytes those passes read (``passes`` times the store's size).
    peak
        Planned peak bytes of the process driving the job (the largest step).
    task_peak
        Planned peak bytes of one task (what a worker holds).
    steps
        ``(name, bytes)`` of each planned allocation, for the message.
    rank_caps
        Largest ranks the budget allows per bond (TT) or mode (Tucker).
    notes
        Anything else worth stating.
    """

    what: str
    budget: int
    passes: int
    bytes_read: int
    peak: int
    task_peak: int
    steps: list[tuple[str, int]] = field(default_factory=list)
    rank_caps: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def fits(self) -> bool:
        return self.peak <= self.budget and self.task_peak <= self.budget

    def describe(self) -> str:
        """One paragraph: passes, bytes read, peak memory and the budget."""
        caps = ", ".join(f"{k} <= {v}" for k, v in self.rank_caps.items())
        text = (f"{self.what}: {self.passes} passes over the store reading "
                f"{format_bytes(self.bytes_read)}, peak {format_bytes(self.peak)} "
                f"(a task {format_bytes(self.task_peak)}) of a {format_bytes(self.budget)} "
                "budget")
        if caps:
            text += f"; ranks {caps}"
        if self.notes:
            text += "; " + "; ".join(self.notes)
        return text

    def to_dict(self) -> dict[str, Any]:
        return {"what": self.what, "budget": self.budget, "passes": self.passes,
                "bytes_read": self.bytes_read, "peak": self.peak, "task_peak": self.task_peak,
                "steps": [[n, b] for n, b in self.steps], "rank_caps": dict(self.rank_caps),
                "notes": list(self.notes)}

    def check(self) -> Plan:
        """Raise :class:`BudgetError` with the numbers when the plan does not fit."""
        if self.fits:
            return self
        worst = max(self.steps, key=lambda s: s[1]) if self.steps else ("the job", self.peak)
        need = max(self.peak, self.task_peak)
        short = (f"needs at least {format_bytes(need)} but the budget is "
                 f"{format_bytes(self.budget)}")
        head = f"{self.what} {short}"
        parts = (f"largest part: {worst[0]}, {format_bytes(worst[1])}",
                 f"{self.passes} passes, {format_bytes(self.bytes_read)} to read")
        remedy = (f"raise --memory to {format_bytes(need * 1.05)} or more, or use smaller "
                  "tiles or ranks")
        raise BudgetError(f"{head} ({'; '.join(parts)}); {remedy}", self, head,
                          (*parts, remedy), short)
