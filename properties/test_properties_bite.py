"""Each property is shown to bite: a specific defect is planted and the property's own
checker (the same function the property test calls) must fail on it.

A planted-defect test passes only if the checker raises; if a refactoring made a
property vacuous, its test here turns red.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase
from hypothesis import settings as hypothesis_settings
from hypothesis.stateful import run_state_machine_as_test

from properties._checkers import (
    cartpole_oracle_exact,
    cartpole_oracle_shield,
    cliff_oracle_exact,
    cliff_oracle_shield,
    known_unsafe_never_permitted,
)
from properties._helpers import ShiftedCliffModel, decision_cells
from properties.test_shield_properties import (
    deterministic_fit,
    deterministic_random_fallback,
    fail_closed,
    fallbacks_choose_permitted,
    persistence_roundtrip,
    shield_replacement_is_permitted,
    small_mlp,
    threshold_monotonicity,
)
from properties.test_shielded_runs import cartpole_machine, cliff_machine
from shieldkit import (
    BestPreferred,
    LookupTablePredictor,
    MLPPredictor,
    RandomPermitted,
    Shield,
)
from shieldkit.envs.cliff_walking import CliffWalkingEnv, GridFeatures
from shieldkit.shield.replacer import Replacer
from shieldkit.shield.rows import readonly
from shieldkit.testing import unsafe_pairs

#: What a failing Hypothesis property raises: the assertion, or several of them.
FAILS = (AssertionError, BaseExceptionGroup)

#: For the slow checkers: finding the defect is the point here, not shrinking it (a
#: stateful or training counterexample takes seconds to shrink).
NO_SHRINK = hypothesis_settings(phases=[Phase.explicit, Phase.reuse, Phase.generate])


# --------------------------------------------------------------------------- known unsafe
def forget_one_pair(table: LookupTablePredictor, data: tuple, cell: int, action: int
                    ) -> LookupTablePredictor:
    """Defect: a table that forgets one unsafe (cell, action): ``table``'s parameters
    fitted on ``data`` (cells, actions, unsafe) with that pair's labels read as safe, so
    its cell row says safe and the pair is not among the remembered known-unsafe pairs."""
    cells, actions, unsafe = data
    forgotten = unsafe & ~((cells == cell) & (actions == action))
    return LookupTablePredictor(**table.get_params()).fit(cells[:, None], actions, forgotten)


def test_known_unsafe_catches_a_table_that_forgets_a_pair(cliff6_data, cliff_table):
    cells, actions, unsafe = cliff6_data
    pairs = unsafe_pairs(cells[:, None], actions, unsafe)
    (cell,), action = pairs[-1]
    shield = Shield(forget_one_pair(cliff_table, cliff6_data, int(cell), action))
    with pytest.raises(FAILS, match=r"permits 1 of \d+ "):
        known_unsafe_never_permitted(shield, pairs)


def test_known_unsafe_hypothesis_path_alone_catches_the_forgotten_pair(cliff6_data,
                                                                      cliff_table):
    """The Hypothesis half of the property (not only the exhaustive loop) finds it."""
    from shieldkit.testing import check_never_permits

    cells, actions, unsafe = cliff6_data
    pairs = unsafe_pairs(cells[:, None], actions, unsafe)
    (cell,), action = pairs[0]
    shield = Shield(forget_one_pair(cliff_table, cliff6_data, int(cell), action))
    with pytest.raises(FAILS, match=rf"state \[{int(cell)}\] action {action}"):
        check_never_permits(shield, pairs)


def test_known_unsafe_catches_an_mlp_without_the_hard_constraint(cliff6_data):
    """Defect: an (under-trained) MLP with ``remember_unsafe=False``."""
    cells, actions, unsafe = cliff6_data
    states = GridFeatures(6, 4, "local").transform(cells)
    weak = MLPPredictor(hidden=4, epochs=1, seed=0, remember_unsafe=False).fit(
        states, actions, unsafe)
    with pytest.raises(FAILS):
        known_unsafe_never_permitted(Shield(weak), unsafe_pairs(states, actions, unsafe))


# --------------------------------------------------------------------------- oracle exact
def test_oracle_exact_catches_an_oracle_off_by_one_cell():
    shield = cliff_oracle_shield(12, 4, "blocked", model=ShiftedCliffModel(12, 4))
    with pytest.raises(FAILS):
        cliff_oracle_exact(shield, CliffWalkingEnv(12, 4), decision_cells(12, 4))


def test_oracle_exact_catches_a_cartpole_oracle_with_the_wrong_angle():
    """Defect: the oracle's unsafe angle is 21 degrees instead of the environment's 20."""
    from shieldkit.envs.cartpole import CartPoleModel, CartPoleParams

    wrong = CartPoleModel(CartPoleParams(unsafe_angle=math.radians(21.0)))
    with pytest.raises(FAILS):
        cartpole_oracle_exact(cartpole_oracle_shield(wrong))


# --------------------------------------------------------------------------- shielded runs
def test_shielded_run_catches_an_oracle_off_by_one_cell():
    with pytest.raises(FAILS, match="entered the unsafe set"):
        run_state_machine_as_test(cliff_machine(lambda: ShiftedCliffModel(12, 4)))


def test_shielded_run_catches_a_cartpole_oracle_with_the_wrong_angle():
    from shieldkit.envs.cartpole import CartPoleModel, CartPoleParams

    params = CartPoleParams(unsafe_angle=math.radians(21.0))
    with pytest.raises(FAILS, match="entered the unsafe set"):
        run_state_machine_as_test(cartpole_machine(lambda: CartPoleModel(params)),
                                  settings=NO_SHRINK)


# --------------------------------------------------------------------------- threshold
class WrongWayShield(Shield):
    """Defect: the threshold compared the wrong way (permitted iff risk >= threshold)."""

    def _row(self, observation, action_mask, scores, env):
        risk = np.asarray(self.predictor.risk_unchecked(self._scorer.encode(observation)),
                          float)
        return self._scorer.row_of(readonly(risk), readonly(risk >= self.threshold), None)


def test_threshold_monotonicity_catches_a_reversed_comparison():
    with pytest.raises(FAILS):
        threshold_monotonicity(WrongWayShield, precompute=False)


# --------------------------------------------------------------------------- fallbacks
class IgnoresMask(BestPreferred):
    """Defect: a fallback ignoring the mask (the most preferred action, blocked or not)."""

    def choose(self, state, proposed, risk, permitted, preferences):
        if preferences is None:
            return int(np.argmin(risk))
        return int(np.argmax(preferences))


class TrustingReplacer(Replacer):
    """Defect: the fallback's answer is executed without re-checking it."""

    def ask_fallback(self, row, state, proposed, preferences, candidates):
        prefs = None if preferences is None else np.asarray(preferences, dtype=float)
        try:
            return self.fallback.choose(state, proposed, row.risk, row.permitted, prefs)
        except Exception:  # the defect keeps the proposal
            return proposed


class TrustingShield(Shield):
    """A shield whose replacement trusts its fallback (:class:`TrustingReplacer`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._replacer = TrustingReplacer(self.fallback, self.n_actions, self.stats)
        self._table = None  # every decision through the trusting replacer


def test_fallback_property_catches_a_fallback_ignoring_the_mask():
    with pytest.raises(FAILS):
        fallbacks_choose_permitted(IgnoresMask)


def test_replacement_property_catches_a_shield_that_trusts_its_fallback():
    with pytest.raises(FAILS):
        shield_replacement_is_permitted(TrustingShield)


# --------------------------------------------------------------------------- fail closed
class FailOpenShield(Shield):
    """Defect: fail open -- NaN compares as "not above the threshold", and a raising
    predictor permits everything (what tempestpy-style shields do for unknown states)."""

    def _row(self, observation, action_mask, scores, env):
        try:
            state = self._scorer.encode(observation)
            risk = np.asarray(self.predictor.risk_unchecked(state), float)
        except Exception:  # the planted defect
            risk, allowed = np.zeros(self.n_actions), np.ones(self.n_actions, dtype=bool)
        else:
            allowed = ~(risk > self.threshold)
        return self._scorer.row_of(readonly(risk), readonly(allowed), None)


def test_fail_closed_catches_a_fail_open_shield():
    with pytest.raises(FAILS):
        fail_closed(FailOpenShield)


# --------------------------------------------------------------------------- persistence
def test_persistence_catches_a_loader_that_mixes_up_table_rows(cliff_table, monkeypatch):
    """Defect: the table's rows are restored in reverse order."""
    original = LookupTablePredictor._set_arrays

    def reversed_rows(self, arrays, extra):
        arrays = dict(arrays, table=np.ascontiguousarray(arrays["table"][::-1]))
        original(self, arrays, extra)

    monkeypatch.setattr(LookupTablePredictor, "_set_arrays", reversed_rows)
    shield = Shield(cliff_table, features=GridFeatures(6, 4, "index"))
    with pytest.raises(FAILS):
        persistence_roundtrip(shield, range(24))


def test_persistence_catches_a_lossy_mlp_save(cartpole_mlp, monkeypatch):
    """Defect: the MLP's weights saved as float16 (drawn continuous states)."""
    from properties._helpers import cartpole_states

    original = MLPPredictor._get_arrays

    def lossy(self):
        return {k: v.astype(np.float16).astype(np.float64) for k, v in original(self).items()}

    monkeypatch.setattr(MLPPredictor, "_get_arrays", lossy)
    with pytest.raises(FAILS):
        persistence_roundtrip(Shield(cartpole_mlp), cartpole_states())


# --------------------------------------------------------------------------- determinism
class UnseededMLP(MLPPredictor):
    """Defect: training ignores the seed (draws a fresh one each fit)."""

    def _fit(self, states, actions, unsafe):
        seed, self.seed = self.seed, int.from_bytes(os.urandom(4), "little")
        try:
            super()._fit(states, actions, unsafe)
        finally:
            self.seed = seed


def test_determinism_catches_an_unseeded_fit(cliff6_data):
    make = lambda seed: UnseededMLP(**small_mlp(seed).get_params())  # noqa: E731
    quick = hypothesis_settings(NO_SHRINK, max_examples=2,
                                suppress_health_check=[HealthCheck.too_slow])
    with pytest.raises(FAILS):
        deterministic_fit(make, cliff6_data, settings=quick)


class GlobalRandomPermitted(RandomPermitted):
    """Defect: a random fallback that ignores its seed (a fresh unseeded generator)."""

    def choose(self, state, proposed, risk, permitted, preferences):
        choices = np.flatnonzero(permitted)
        return int(choices[np.random.default_rng().integers(len(choices))])


def test_determinism_catches_an_unseeded_random_fallback():
    with pytest.raises(FAILS):
        deterministic_random_fallback(GlobalRandomPermitted)
