"""Argument parsing for the ``shieldkit`` command: one clear line per input error, and
the exit statuses.

Every error names the argument, gives the value and says what was expected, in one line
(``shieldkit reproduce: error: argument --seeds: 'abc' is not an int >= 1``), and is
reported before any computation starts.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import NoReturn

#: Exit statuses of ``shieldkit`` (the same for every subcommand).
EXIT_OK = 0
#: ``shieldkit verify`` found false permits (the report is written).
EXIT_FALSE_PERMITS = 1
#: Bad input: an argument, an ``--out`` that cannot be written or holds another run, a
#: ``--shield`` file that cannot be loaded; one line on stderr, before any work.
EXIT_BAD_INPUT = 2
#: An unexpected error (a bug, or the system failing, for example a full disk); the
#: traceback is printed.
EXIT_INTERNAL = 3
#: Interrupted (Ctrl-C, SIGINT): one line on stderr says what was kept (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: The exit statuses, for the ``--help`` epilogs.
EXIT_CODES = f"""exit status:
  {EXIT_OK}    success
  {EXIT_FALSE_PERMITS}    verify: the shield permits an unsafe action (false permits found)
  {EXIT_BAD_INPUT}    bad input (an argument, an --out that cannot be written or holds another
       run, a --shield file that cannot be loaded): one line on stderr, before any work
  {EXIT_INTERNAL}    unexpected error (a bug, or the system, e.g. a full disk): traceback on stderr
  {EXIT_INTERRUPTED}  interrupted (Ctrl-C): one line on stderr; reproduce keeps the finished runs
       and prints the command that resumes
Set SHIELDKIT_TRACEBACK=1 to see the traceback of a bad-input error too."""


class Interrupted(Exception):
    """A subcommand was interrupted; ``str(exc)`` is the one line that says what was kept
    and how to go on (printed by ``shieldkit.cli.main``, exit status 130)."""


def ignore_sigint() -> None:
    """Ignore SIGINT in this process: the initializer of the worker processes. A Ctrl-C
    at a terminal signals the whole process group; the parent alone stops the run (and
    joblib ends its workers), so no worker prints a traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (the usage is left to ``--help``),
    and whose ``--help`` ends with the exit statuses."""

    def format_help(self) -> str:
        return f"{super().format_help().rstrip()}\n\n{EXIT_CODES}\n"

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def fail(prog: str, message: str) -> NoReturn:
    """Exit with status 2 and one error line, as the parser does."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    raise SystemExit(2)


def _int(text: str, expected: str, low: int | None = None) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or (low is not None and value < low):
        raise argparse.ArgumentTypeError(f"{text!r} is not {expected}")
    return value


def positive_int(text: str) -> int:
    """An int >= 1."""
    return _int(text, "an int >= 1", 1)


def non_negative_int(text: str) -> int:
    """An int >= 0."""
    return _int(text, "an int >= 0", 0)


def any_int(text: str) -> int:
    """Any int."""
    return _int(text, "an int")


#: Seeds are ints in [0, 2**63): numpy's SeedSequence takes no negative seed, torch's
#: generator none of 2**64 or more.
SEED_LIMIT = 2**63


def seed(text: str) -> int:
    """A seed: an int >= 0 and < 2**63."""
    value = _int(text, "an int >= 0 and < 2**63", 0)
    if value >= SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"{text!r} is not an int >= 0 and < 2**63")
    return value


def jobs(text: str) -> int:
    """An int >= 1, or -1 for every core."""
    value = _int(text, "an int >= 1, or -1 for every core", -1)
    if value == 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be an int >= 1, or -1 for every core")
    return value


def probability(text: str) -> float:
    """A float in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number in [0, 1]") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number in [0, 1]")
    return value


def existing_file(text: str) -> str:
    """A path to an existing, readable file."""
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not an existing file")
    return text
