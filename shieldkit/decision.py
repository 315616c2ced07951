"""Moved to :mod:`shieldkit.shield.decision` (the shield package); the old names keep
working with a ``DeprecationWarning`` until shieldkit 0.4. ``from shieldkit import
Decision, ShieldStats`` is the stable spelling."""

from shieldkit._moved import moved_module

__getattr__, __dir__ = moved_module(__name__, {
    name: "shieldkit.shield.decision"
    for name in ("permitted", "permits", "valid_risk", "Decision", "BatchDecision",
                 "ShieldStats")
})
