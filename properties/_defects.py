"""Planted defects shared by the property suites and the tests that reuse them: each
is a realistic bug a property must catch (one copy here; the suites import it)."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.envs.transition_table import TransitionTableModel
from shieldkit.formal import RiskBudgetShield


class LastOutcomeWins(TransitionTableModel):
    """Defect: the probability of the unsafe outcomes assigned with ``=`` instead of
    accumulated with ``+=`` (the last unsafe outcome's probability wins)."""

    def __init__(self, transitions: Any, unsafe: Any, *, tolerance: float = 0.0) -> None:
        super().__init__(transitions, unsafe, tolerance=tolerance)
        probability = np.zeros((self.n_states, self.n_actions))
        for s in range(self.n_states):
            for a in range(self.n_actions):
                for prob, next_state, reward, *_ in transitions[s][a]:
                    if unsafe(s, a, int(next_state), float(reward)):
                        probability[s, a] = float(prob)  # the defect: = for +=
        self.unsafe_probability = probability
        self.unsafe_table = probability > self.tolerance


class ForgetsTheCharge(RiskBudgetShield):
    """Defect: the update forgets to subtract q(s, a): b' = min(1, v(s') + b)."""

    def _budget_at(self, s):
        if self._pending is not None:
            self._pending = None
            self.budget = min(1.0, self._v_list[s] + self.budget)
        return super()._budget_at(s)
