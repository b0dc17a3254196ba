"""The ``ttbtf`` parser: the options of every command and the commands, in their order."""

from __future__ import annotations

import argparse
from typing import Any

import ttcore

from . import bench, coding, data
from . import btf as cli_btf
from . import scale as cli_scale
from .common import EPILOG_INPUT, Parser, _add_input

#: The options every command takes, before or after the command's name: (flags, options).
SHARED: tuple[tuple[tuple[str, ...], dict[str, Any]], ...] = (
    (("--json",), {"action": "store_true",
                   "help": "print one JSON object on stdout (for scripts)"}),
    (("-q", "--quiet"), {"action": "store_true", "help": "no progress bars"}),
    (("--progress",), {"action": "store_true",
                       "help": "progress bars even when stderr is not a terminal"}),
    (("-v", "--verbose"), {"action": "count", "default": 0,
                           "help": "log what happens on stderr (-vv: more)"}),
    (("--debug",), {"action": "store_true", "help": "show tracebacks on failure"}),
)


def _shared(parser: argparse.ArgumentParser, defaults: bool) -> None:
    """Add :data:`SHARED` to ``parser``; a command's copy has no defaults of its own, so an
    option given before the command's name is not reset by the command's parser."""
    g = parser.add_argument_group("options of every command (before or after COMMAND)")
    for flags, kw in SHARED:
        g.add_argument(*flags, **(kw if defaults else dict(kw, default=argparse.SUPPRESS)))


def _completion(parser: argparse.ArgumentParser) -> None:
    """``--print-completion bash|zsh|tcsh``: the shell completion script, made by shtab."""
    import shtab

    shtab.add_argument_to(parser, ["--print-completion"],
                          help="print a shell completion script and exit (bash: "
                               "eval \"$(ttbtf --print-completion bash)\")")



def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ttbtf``."""
    common = Parser(add_help=False)
    _shared(common, defaults=False)

    parser = Parser(
        prog="ttbtf",
        description="Compress and inspect bidirectional texture functions (BTFs) with the "
        "tensor train (TT-SVD) and, for comparison, Tucker / N-SVD (HOSVD + HOOI).",
        epilog=f"Start with 'ttbtf compare' ({bench.versus()} on the built-in material), then "
        "'ttbtf compress -o m.ttbtf', 'ttbtf info m.ttbtf' and 'ttbtf decode m.ttbtf --slice "
        "40,40 -o s.png'. 'ttbtf COMMAND --help' explains each command. Shell completion: "
        "eval \"$(ttbtf --print-completion bash)\" (or zsh, tcsh).",
    )
    parser.add_argument("-V", "--version", action="version",
                        version=f"ttbtf {ttcore.__version__}")
    _shared(parser, defaults=True)
    _completion(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)


    data.add_synth(sub, common)
    data.add_info(sub, common)
    coding.add_compress(sub, common)
    coding.add_decode(sub, common)
    cli_scale.add_batch(sub, common)
    cli_btf.add_convert(sub, common, _add_input, EPILOG_INPUT)
    bench.add_compare(sub, common)
    bench.add_bench(sub, common)
    return parser
