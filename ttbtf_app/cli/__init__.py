"""The ``ttbtf`` command line (imports no GUI or plotting library at import time).

Exit codes: 0 success, 2 bad usage or bad input (one line on stderr), 1 anything else
(one line on stderr, no traceback; ``--debug`` shows it), 128 + the signal number when
interrupted by SIGINT (130) or SIGTERM (143) before the output was complete - the old
output is then untouched and no temporary file is left. A signal that arrives once the
output is complete lets the command finish normally.

The modules: :mod:`.common` (errors, option parsers, progress, output, opening the input),
one module per group of commands - :mod:`.data` (``synth``, ``info``), :mod:`.coding`
(``compress``, ``decode``), :mod:`.bench` (``compare``, ``bench``), :mod:`.scale`
(streamed ``compress``, ``batch``), :mod:`.btf` (``.btf`` files, ``convert``) - each with an
``add_*(sub, common)`` that adds its subparser, :mod:`.parser` (``build_parser``: the
top-level parser and the order of the commands) and :mod:`.run` (``main``: exit codes,
one-line errors, signals).
"""

from .common import Bar, UsageError
from .parser import build_parser
from .run import main

__all__ = ["Bar", "UsageError", "build_parser", "main"]
