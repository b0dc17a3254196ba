"""The larger fuzz run: thousands of cases from the generators of ``tests/fuzzing.py``.

The same generators and checker as ``tests/app/test_fuzz.py`` (which runs a few
hundred in CI); here many more, and the counts: cases per generator, exit codes,
problems (listed), the slowest case. Not part of CI.

Run::

    flock /work/heavy.lock env PYTHONPATH=. python benchmarks/bench_fuzz.py --cases 3000 \\
        [--seed 1] [--limit 20] [--minutes 18] [--workdir DIR]

``--minutes`` (or ``--until``) stops after the case in progress and reports the cases that ran (``cases``
against ``cases_asked``). (A signal would reach the command line's own handler inside a
case and count as that case's failure, so the time budget is the way to stop early.)
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import fuzzing  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=3000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--limit", type=float, default=fuzzing.TIME_LIMIT,
                   help="seconds a case may take before it counts as a hang")
    p.add_argument("--minutes", type=float, default=None,
                   help="stop after this many minutes and report the cases that ran")
    p.add_argument("--until", type=float, default=None, metavar="EPOCH",
                   help="stop at this wall-clock time (seconds since the epoch, e.g. "
                   "$(date -d 07:15 +%%s)): for a run that waits for a lock")
    p.add_argument("--workdir", type=Path, default=None)
    args = p.parse_args()
    t0 = time.perf_counter()
    stop = []
    results: list[fuzzing.Result] = []
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        for r in fuzzing.cases(Path(tmp), args.cases, args.seed, args.limit):
            results.append(r)
            if args.minutes is not None and time.perf_counter() - t0 > 60 * args.minutes:
                stop.append(f"--minutes {args.minutes:g}")
            if args.until is not None and time.time() > args.until:
                stop.append(f"--until {time.strftime('%H:%M:%S', time.gmtime(args.until))} UTC")
            if stop:
                break
    seconds = time.perf_counter() - t0
    per_kind: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for r in results:
        per_kind[r.case.kind][f"exit {r.code}"] += 1
        per_kind[r.case.kind]["problems"] += bool(r.problems)
    slowest = max(results, key=lambda r: r.seconds, default=None)
    print(f"command: {' '.join(sys.argv)}")
    print(f"load: {os.getloadavg()}  wall: {seconds:.1f} s")
    print(json.dumps({"cases": len(results), "cases_asked": args.cases,
                      "stopped_by": stop[0] if stop else None, "seed": args.seed,
                      "problems": sum(bool(r.problems) for r in results),
                      "per_generator": {k: dict(v) for k, v in sorted(per_kind.items())},
                      "slowest": None if slowest is None else {
                          "seconds": round(slowest.seconds, 2),
                          "case": f"{slowest.case.kind}: {slowest.case.what}"}},
                     indent=1))
    for r in results:
        if r.problems:
            print(f"PROBLEM {r.case.kind} ({r.case.what}) {r.case.argv}: {r.problems}; "
                  f"stderr: {r.stderr[:300]!r}")
    return 1 if any(r.problems for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
