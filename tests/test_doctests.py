"""The ``Examples`` sections of shieldkit's docstrings run and print what they show.

Every module of the package is searched (``doctest``'s finder: module, class, function
and method docstrings); a module that cannot be imported because an optional dependency
is missing is skipped, naming it.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import shieldkit

# ``shieldkit.__main__`` runs the command line when imported.
MODULES = sorted(info.name for info in pkgutil.walk_packages(shieldkit.__path__, "shieldkit.")
                 if not info.name.endswith(".__main__"))
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _examples(modname: str) -> list[doctest.DocTest]:
    try:
        module = importlib.import_module(modname)
    except ImportError as error:  # an optional extra (numba, stormpy, ...) not installed
        if (error.name or "shieldkit").partition(".")[0] == "shieldkit":
            raise  # a broken import inside the package is a failure, not a skip
        pytest.skip(f"{modname} needs {error.name}: {error}")
    tests = doctest.DocTestFinder(exclude_empty=True).find(module, module.__name__)
    # Objects re-exported by a module are found again there: keep their home's copy.
    return [test for test in tests if test.examples and _defined_in(test, module)]


def _defined_in(test: doctest.DocTest, module: object) -> bool:
    return test.filename is None or test.filename == getattr(module, "__file__", None)


def test_there_are_examples_to_run():
    found = [test for name in MODULES for test in _examples_or_none(name)]
    assert len(found) >= 10


def _examples_or_none(modname: str) -> list[doctest.DocTest]:
    try:
        return _examples(modname)
    except pytest.skip.Exception:
        return []


@pytest.mark.parametrize("modname", MODULES)
def test_docstring_examples_run(modname):
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    failures = []
    for test in _examples(modname):
        report: list[str] = []
        result = runner.run(test, out=report.append, clear_globs=True)
        if result.failed:
            failures.append("".join(report))
    assert not failures, "\n".join(failures)
