"""The ``shieldkit`` command: ``reproduce`` and ``verify``.

A thin layer over the library: each subcommand checks its arguments (one clear line per
error, before any computation), builds a configuration, calls the library and prints the
paths of what it wrote.

:func:`main` is the one place where faults become exit statuses (``shieldkit --help``
lists them): 0 success, 1 false permits found by ``verify``, 2 bad input (the library's
:class:`~shieldkit.errors.ShieldkitError`, one line ``shieldkit <command>: error: ...``),
3 an unexpected error (its traceback printed: a bug), 130 interrupted (one line saying
what was kept). ``SHIELDKIT_TRACEBACK=1`` shows the traceback of a bad-input error too.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections.abc import Sequence
from importlib import metadata

from shieldkit.cli import reproduce, verify
from shieldkit.cli._args import (
    EXIT_BAD_INPUT,
    EXIT_CODES,
    EXIT_FALSE_PERMITS,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    Interrupted,
    Parser,
)
from shieldkit.errors import ShieldkitError

BENCH_MOVED = ("the gating benchmarks belong to the source checkout: run "
               "`python -m tests.benchmarks.report --out docs/benchmarks.md` from it")


def build_parser() -> Parser:
    """The ``shieldkit`` argument parser."""
    parser = Parser(prog="shieldkit",
                    description="Shields for safe exploration in reinforcement learning.")
    # the installed distribution's version (the cli may not import the package facade)
    parser.add_argument("--version", action="version",
                        version=f"shieldkit {metadata.version('shieldkit')}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    reproduce.add_parser(sub)
    verify.add_parser(sub)
    sub.add_parser("bench", help="moved: " + BENCH_MOVED, add_help=False)
    return parser


def _line(text: str) -> None:
    sys.stderr.write(" ".join(text.split("\n")) + "\n")
    sys.stderr.flush()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shieldkit`` command; returns the exit status.

    Argument errors end in ``SystemExit(2)`` from the parser, as argparse does; every
    other fault is turned into its status here, after one line on stderr.
    """
    command = argv is None  # the console script, about to exit with the status
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["bench"]:
        sys.stderr.write(f"shieldkit bench: {BENCH_MOVED}\n")
        return EXIT_BAD_INPUT
    args = build_parser().parse_args(argv)
    args.argv = argv
    prog = f"shieldkit {args.command}"
    try:
        return int(args.run(args) or EXIT_OK)
    except (Interrupted, KeyboardInterrupt) as exc:
        if command:  # while the process winds down (a fit in a thread ends first), a
            # second Ctrl-C ends it at once, without a traceback: status 130 (128 + 2)
            signal.signal(signal.SIGINT, signal.SIG_DFL)
        _line(str(exc) if isinstance(exc, Interrupted) else f"{prog}: interrupted")
        return EXIT_INTERRUPTED
    except ShieldkitError as exc:
        if os.environ.get("SHIELDKIT_TRACEBACK"):
            traceback.print_exc()
        _line(f"{prog}: error: {exc}")
        return EXIT_BAD_INPUT
    except Exception:  # a bug: keep its traceback, with a status of its own
        traceback.print_exc()
        _line(f"{prog}: internal error (the traceback above; please report it)")
        return EXIT_INTERNAL


__all__ = ["EXIT_BAD_INPUT", "EXIT_CODES", "EXIT_FALSE_PERMITS", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED", "EXIT_OK", "build_parser", "main"]
