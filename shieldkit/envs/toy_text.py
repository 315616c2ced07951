"""Moved: :mod:`shieldkit.envs.transition_table` (the models) and
:func:`shieldkit.oracle_shields.oracle_shield`. The old names keep working with a
``DeprecationWarning`` until shieldkit 0.4 (see the deprecation policy in the docs)."""

from shieldkit._moved import moved_module

__getattr__, __dir__ = moved_module(__name__, {
    "TransitionTableModel": "shieldkit.envs.transition_table",
    "OutcomePredicate": "shieldkit.envs.transition_table",
    "CLIFF_REWARD": "shieldkit.envs.transition_table",
    "cliff_fall": "shieldkit.envs.transition_table",
    "frozen_lake_holes": "shieldkit.envs.transition_table",
    "oracle_shield": "shieldkit.oracle_shields",
})
