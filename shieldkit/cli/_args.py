"""Argument parsing for the ``shieldkit`` command: one clear line per input error.

Every error names the argument, gives the value and says what was expected, in one line
(``shieldkit reproduce: error: argument --seeds: 'abc' is not an int >= 1``), and is
reported before any computation starts.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import NoReturn


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (the usage is left to ``--help``)."""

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
