"""Moved to :mod:`shieldkit.evaluation` (``compare``, ``Comparison``); the old names keep
working with a ``DeprecationWarning`` until shieldkit 0.4. ``from shieldkit import
compare, Comparison`` is the stable spelling."""

from shieldkit._moved import moved_module

__getattr__, __dir__ = moved_module(__name__, {
    "compare": "shieldkit.evaluation.compare",
    "Comparison": "shieldkit.evaluation.comparison",
    "BASELINE": "shieldkit.evaluation.comparison",
    "WINDOWS": "shieldkit.evaluation.comparison",
    "derive_seeds": "shieldkit._seeding",
    "collection_seed": "shieldkit._seeding",
})
