"""Moved to :mod:`shieldkit.verification` (and the reproduction's shields to
:mod:`shieldkit.experiments.shields`); the old names keep working with a
``DeprecationWarning`` until shieldkit 0.4. ``from shieldkit import verify`` is the
stable spelling; the command is ``shieldkit verify``."""

from shieldkit._moved import moved_module

__getattr__, __dir__ = moved_module(__name__, {
    "verify": "shieldkit.verification",
    "VerificationReport": "shieldkit.verification",
    "StateResult": "shieldkit.verification",
    "as_oracle": "shieldkit.verification",
    "certify_blocked": "shieldkit.verification",
    "certify_cells": "shieldkit.verification",
    "default_cliff_shield": "shieldkit.experiments.shields",
    "collect_cliff_data": "shieldkit.experiments.data",
    "collect_cartpole_data": "shieldkit.experiments.data",
    "cliff_decision_cells": "shieldkit.experiments.data",
    "sample_boxes": "shieldkit.experiments.data",
    "mlp_risk_bounds": "shieldkit.experiments.data",
})
