"""The shield: the permission rule, the counters, the precomputed table, the live scorer,
the replacer, and the contract of shields that carry state through an episode.

Read top to bottom: :mod:`~shieldkit.shield.core` (:class:`Shield` and one decision),
:mod:`~shieldkit.shield.table` and :mod:`~shieldkit.shield.scorer` (the scored rows of
:mod:`~shieldkit.shield.rows`), :mod:`~shieldkit.shield.replacer` (a blocked proposal),
:mod:`~shieldkit.shield.decision` (the rule, the records, the counters),
:mod:`~shieldkit.shield.batch` (many at once) and :mod:`~shieldkit.shield.stateful`.
"""

from shieldkit.shield.core import MAX_PRECOMPUTED_OBSERVATIONS, Shield
from shieldkit.shield.decision import (
    BatchDecision,
    Decision,
    ShieldStats,
    permits,
    permitted,
    valid_risk,
)
from shieldkit.shield.saving import check_n_actions, load_shield
from shieldkit.shield.stateful import StatefulShield

__all__ = ["MAX_PRECOMPUTED_OBSERVATIONS", "BatchDecision", "Decision", "Shield",
           "ShieldStats", "StatefulShield", "check_n_actions", "load_shield", "permits",
           "permitted", "valid_risk"]
