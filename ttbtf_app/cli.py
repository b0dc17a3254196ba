"""The ``ttbtf`` command line (imports no GUI library)."""

from __future__ import annotations

import argparse
import sys

import ttcore


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ttbtf``."""
    parser = argparse.ArgumentParser(
        prog="ttbtf",
        description="Compress and inspect bidirectional texture functions (BTFs) "
        "with the tensor train and Tucker decompositions.",
    )
    parser.add_argument("--version", action="version", version=f"ttbtf {ttcore.__version__}")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ttbtf``; returns the process exit code."""
    parser = build_parser()
    parser.parse_args(argv)
    parser.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
