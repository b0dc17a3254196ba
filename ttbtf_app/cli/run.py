"""``main``: run one ``ttbtf`` command; exit codes, one-line errors and warnings, signals."""

from __future__ import annotations

import logging
import os
import signal
import sys
import warnings
from typing import Any

from .common import UsageError, _on_signal, _Run
from .parser import build_parser


def _show_warning(message: Warning | str, category: type[Warning], filename: str,
                  lineno: int, file: Any = None, line: str | None = None) -> None:
    """Warnings as one line on stderr, like errors (no file names or source lines)."""
    sys.stderr.write(f"ttbtf: warning: {' '.join(str(message).split())}\n")


#: Messages longer than this are split: a short first line (the cause, at most
#: :data:`FIRST_LINE` characters), the detail after it.
LONG_MESSAGE = 300
FIRST_LINE = 200


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _lines(kind: str, exc: BaseException) -> list[str]:
    first, *rest = _message(exc)
    return [f"ttbtf: {kind}: {first}", *rest]


def _message(exc: BaseException) -> list[str]:
    """The lines of an error: one line, or for a long one the cause first (under
    :data:`LONG_MESSAGE` characters) and the detail after it, indented."""
    text = _one_line(exc)
    if len(text) <= LONG_MESSAGE:
        return [text]
    head = getattr(exc, "headline", None)
    if isinstance(head, str) and len(head) <= FIRST_LINE:
        rest = [" ".join(d.split()) for d in getattr(exc, "details", [])]
    else:
        parts = text.split("; ")
        head, rest = parts[0], parts[1:]
        if len(head) > FIRST_LINE:
            cut = head.rfind(" ", 0, FIRST_LINE - 4)
            cut = cut if cut > 0 else FIRST_LINE - 4
            head, rest = head[:cut] + " ...", ["... " + head[cut:].lstrip(), *rest]
    return [head, *("  " + r for r in rest)]


def _signals(handler: Any) -> dict[int, Any]:
    """Install ``handler`` for SIGINT and SIGTERM (main thread only); return the old ones."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    old = {}
    for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
        if sig is not None:
            old[sig] = signal.signal(sig, handler)
    return old


def _interrupted(exc: KeyboardInterrupt) -> int:
    signum = getattr(exc, "signum", signal.SIGINT)
    what = ""
    if _Run.output is not None:
        what = f"; {_Run.output} was not written (an earlier file there is unchanged)"
    sys.stderr.write(f"ttbtf: interrupted ({signal.Signals(signum).name}){what}\n")
    return 128 + int(signum)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ttbtf``; returns the process exit code."""
    _Run.reset()
    old = _signals(_on_signal)
    try:
        code = _main(argv)
    except KeyboardInterrupt as exc:  # raised by the handler, or before it was installed
        code = _interrupted(exc)
    except BrokenPipeError:           # 'ttbtf ... | head': the reader left, say nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        code = 1
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if _Run.late is not None and code == 0:
        sys.stderr.write(f"ttbtf: note: {signal.Signals(_Run.late).name} arrived after "
                         f"{_Run.output} was complete; finished normally\n")
    return code


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
        if argv is not None:
            args.argv = list(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        warnings.showwarning = _show_warning
        level = logging.WARNING - 10 * min(2, args.verbose)
        logging.basicConfig(level=level, stream=sys.stderr,
                            format="ttbtf: %(levelname)s %(name)s: %(message)s")
        return int(args.func(args))
    except SystemExit as exc:            # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except UsageError as exc:
        sys.stderr.write("\n".join(_lines("error", exc)) + "\n")
        return 2
    except BrokenPipeError:
        raise
    except Exception as exc:  # noqa: BLE001 - the one place that turns errors into exit codes
        if debug:
            raise
        from ttcore import Cancelled
        from ttcore._atomic import OutputError
        from ttcore.format import FormatError

        code = 2 if isinstance(exc, (FormatError, ValueError, IndexError, OutputError,
                                     FileNotFoundError, NotADirectoryError,
                                     IsADirectoryError)) and not isinstance(exc, Cancelled) \
            else 1
        kind = "error" if code == 2 else type(exc).__name__
        sys.stderr.write("\n".join(_lines(kind, exc)) + "\n")
        return code



if __name__ == "__main__":
    sys.exit(main())
