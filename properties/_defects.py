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

    def next_memory(self, memory, observation, action, next_observation, info):
        return min(1.0, self._v_list[self._index(next_observation)] + memory)


# --------------------------------------------------------------------------- specifications
from shieldkit.specs import PastCompiler, StateLabels  # noqa: E402 - appended section


class DropsYesterday(PastCompiler):
    """Defect: the monitor evaluates ``Y a`` (and ``Z a``) as ``a`` now, forgetting the
    step before (the remembered value is ignored)."""

    def yesterday(self, memory, now):
        return now.copy()


class LabelsTheStateLeft(StateLabels):
    """Defect: the product's automaton reads the label of the state *left* (the row's
    state) instead of the state entered (the column's)."""

    def outcome_letters(self, mdp):
        letters = self.state_letters(mdp.n_states)
        sources = np.repeat(np.arange(mdp.n_states * mdp.n_actions),
                            np.diff(mdp.transitions.indptr)) // mdp.n_actions
        return letters[sources]


class SkipsTheInitialLabel(StateLabels):
    """Defect: the product starts as if nothing were true in the initial state (its label
    is never read)."""

    def initial_letters(self, mdp):
        return np.zeros(mdp.n_states, dtype=np.int64)
