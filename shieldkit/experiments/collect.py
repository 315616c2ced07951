"""Moved to :mod:`shieldkit.evaluation.collect`; the old names keep working with a
``DeprecationWarning`` until shieldkit 0.4."""

from shieldkit._moved import moved_module

__getattr__, __dir__ = moved_module(__name__, {
    "Transitions": "shieldkit.evaluation.collect", "collect": "shieldkit.evaluation.collect"})
