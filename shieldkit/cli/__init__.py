"""The ``shieldkit`` command: ``reproduce`` and ``verify``.

A thin layer over the library: each subcommand checks its arguments (one clear line per
error, before any computation), builds a configuration, calls the library and prints the
paths of what it wrote.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from shieldkit.cli import reproduce, verify
from shieldkit.cli._args import Parser

BENCH_MOVED = ("the gating benchmarks belong to the source checkout: run "
               "`python -m tests.benchmarks.report --out docs/benchmarks.md` from it")


def build_parser() -> Parser:
    """The ``shieldkit`` argument parser."""
    parser = Parser(prog="shieldkit",
                    description="Shields for safe exploration in reinforcement learning.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    reproduce.add_parser(sub)
    verify.add_parser(sub)
    sub.add_parser("bench", help="moved: " + BENCH_MOVED, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shieldkit`` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["bench"]:
        sys.stderr.write(f"shieldkit bench: {BENCH_MOVED}\n")
        return 2
    args = build_parser().parse_args(argv)
    return int(args.run(args) or 0)


__all__ = ["build_parser", "main"]
