"""Oracle models from Gymnasium toy-text transition tables."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from properties._defects import LastOutcomeWins
from shieldkit import InvalidInputError, OraclePredictor, Shield, oracle_shield
from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.envs.transition_table import (
    TransitionTable,
    TransitionTableModel,
    cliff_fall,
    frozen_lake_holes,
)
from shieldkit.formal import FiniteMDP
from shieldkit.predictors import SafetyModel
from shieldkit.wrappers import ShieldWrapper


def test_cliff_model_marks_exactly_the_cliff_moves():
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    assert isinstance(model, SafetyModel)
    assert (model.n_states, model.n_actions, model.n_features) == (48, 4, 1)
    # shieldkit's own grid with walls="stay" is Gymnasium's CliffWalking-v1
    np.testing.assert_array_equal(model.unsafe_table, CliffGrid(12, 4, "stay").unsafe)
    assert model.unsafe_actions(np.array([36.0])).tolist() == [False, True, False, False]
    assert model.is_unsafe([25.0], 2) and not model.is_unsafe([25.0], 0)


def test_next_state_alone_sees_nothing_unsafe():
    """The pitfall: a cliff step returns to the start cell, not into a cliff cell."""
    def enters_cliff_cell(state, action, next_state, reward):
        return 37 <= next_state <= 46
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), enters_cliff_cell)
    assert not model.unsafe_table.any()


@pytest.mark.parametrize("slippery", [False, True], ids=["deterministic", "slippery"])
def test_gymnasium_cliff_walking_random_policy_never_falls(slippery):
    env = gym.make("CliffWalking-v1", is_slippery=slippery, max_episode_steps=200)
    shield = oracle_shield(env, cliff_fall)
    wrapped = ShieldWrapper(env, shield, unsafe=cliff_fall)
    rng = np.random.default_rng(0)
    wrapped.reset(seed=0)
    falls = unsafe_proposals = 0
    for _ in range(5000):
        _, reward, terminated, truncated, info = wrapped.step(int(rng.integers(4)))
        falls += reward == -100
        unsafe_proposals += info["shield"]["risk"][info["shield"]["proposed"]] == 1.0
        assert info["cost"] == 0.0 and not info["shield"]["no_safe_action"]
        if terminated or truncated:
            wrapped.reset()
    assert falls == 0 and unsafe_proposals > 100


def test_slippery_table_is_worst_case_and_tolerance():
    env = gym.make("CliffWalking-v1", is_slippery=True)
    strict = TransitionTableModel.from_env(env, cliff_fall)
    # from the start cell "up" slips right into the cliff with probability 1/3
    assert strict.unsafe_probability[36].round(3).tolist() == [0.333, 0.333, 0.333, 0.0]
    assert strict.unsafe_actions([36]).tolist() == [True, True, True, False]
    lenient = TransitionTableModel.from_env(env, cliff_fall, tolerance=0.5)
    assert not lenient.unsafe_actions([36]).any()


def test_frozen_lake_holes():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    model = TransitionTableModel.from_env(env, frozen_lake_holes(env))
    # 4x4 map: SFFF / FHFH / FFFH / HFFG; from cell 1, "down" enters the hole at 5
    assert model.is_unsafe([1], 1) and not model.is_unsafe([1], 2)
    oracle = OraclePredictor(model)
    assert oracle.predict_proba([[1.0], [1.0]], [1, 2]).tolist() == [1.0, 0.0]


def test_validation():
    with pytest.raises(InvalidInputError, match="callable"):
        TransitionTableModel({0: {0: []}}, "reward")
    with pytest.raises(InvalidInputError, match="transition table"):
        TransitionTableModel.from_env(gym.make("CartPole-v1"), cliff_fall)
    with pytest.raises(InvalidInputError, match="tolerance"):
        TransitionTableModel({0: {0: []}}, cliff_fall, tolerance=1.0)
    with pytest.raises(InvalidInputError, match="actions"):
        TransitionTableModel({0: {0: []}, 1: {0: [], 1: []}}, cliff_fall)
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    with pytest.raises(InvalidInputError, match="state index"):
        model.unsafe_actions([48.0])
    with pytest.raises(InvalidInputError, match="state indices"):
        model.unsafe_batch(np.array([[0.5]]), np.array([0]))


# ---------------------------------------------------------------------- the one reader
def test_the_table_is_flattened_in_its_own_order():
    env = gym.make("FrozenLake-v1", is_slippery=True)
    P = env.unwrapped.P
    table = TransitionTable.from_env(env)
    expected = [(s, a, p, nxt, r, done) for s in range(16) for a in range(4)
                for p, nxt, r, done in P[s][a]]
    got = list(zip(table.state.tolist(), table.action.tolist(), table.probability.tolist(),
                   table.next_state.tolist(), table.reward.tolist(),
                   table.terminated.tolist(), strict=True))
    assert got == expected and len(table) == len(expected) > 16 * 4  # slippery: 3 each
    assert (table.n_states, table.n_actions) == (16, 4)
    assert table.initial.tolist() == [1.0] + [0.0] * 15  # initial_state_distrib
    assert TransitionTable.read(P).initial is None  # a bare table has no start
    holes = table.outcomes_where(frozen_lake_holes(env))
    desc = np.asarray(env.unwrapped.desc).reshape(-1)
    np.testing.assert_array_equal(holes, desc[table.next_state] == b"H")


def _lake_with(outcome):
    """FrozenLake's table with P[0][0] replaced by ``[outcome]``."""
    table = {s: dict(actions) for s, actions in
             gym.make("FrozenLake-v1").unwrapped.P.items()}
    table[0] = {**table[0], 0: [outcome]}
    return table


@pytest.mark.parametrize(("table", "fragment"), [
    ([], "== [], expected a table"),
    ({0: {}}, "at least one state and action"),
    ({0: {0: []}, 2: {0: []}}, "must have the states 0 .. 1 as keys"),
    ({0: {0: []}, 1: {0: [], 1: []}}, "[1] has 2 actions"),
    ({0: {1: []}}, "[0][0] is missing or not a list of outcomes"),
    (_lake_with((1.0, 16, 0.0, False)), "[0][0] holds next_state == 16, expected a state "
                                        "in [0, 16)"),
    (_lake_with((1.0, True, 0.0, False)), "next_state == True"),
    (_lake_with((-0.5, 1, 0.0, False)), "prob == -0.5"),
    (_lake_with((1.0, 1)), "[0][0] holds (1.0, 1), expected (prob, next_state, reward, "
                           "terminated)"),
    (_lake_with((1.0, 1, None, False)), "reward == None"),
], ids=["empty", "no-actions", "missing-state", "ragged", "missing-action", "next-out",
        "next-bool", "prob-negative", "short", "reward-none"])
def test_the_model_and_the_mdp_reject_a_bad_table_alike(table, fragment):
    """One reader: the oracle model and the formal MDP name the same defect, each under
    its own name for the table."""
    with pytest.raises(InvalidInputError) as model_error:
        TransitionTableModel(table, cliff_fall)
    with pytest.raises(InvalidInputError) as mdp_error:
        FiniteMDP.from_gymnasium(SimpleNamespace(P=table), cliff_fall)
    assert fragment in str(model_error.value) and fragment in str(mdp_error.value)
    assert "transitions" in str(model_error.value)
    assert "env.unwrapped.P" in str(mdp_error.value)


@pytest.mark.parametrize("make", [
    lambda: gym.make("CliffWalking-v1", is_slippery=True),
    lambda: gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True),
], ids=["cliff-slippery", "lake-8x8-slippery"])
def test_the_model_and_the_mdp_read_the_same_risk(make):
    env = make()
    unsafe = cliff_fall if "Cliff" in env.spec.id else frozen_lake_holes(env)
    model = TransitionTableModel.from_env(env, unsafe)
    mdp = FiniteMDP.from_gymnasium(env, unsafe)
    np.testing.assert_allclose(model.unsafe_probability, mdp.one_step_risk(), rtol=0,
                               atol=1e-12)
    assert model.unsafe_probability.max() > 0


# ---------------------------------------------------------------------- slippery FrozenLake
# Actions with several unsafe outcomes: on a slippery lake an action moves in its
# direction or either perpendicular one, so it can reach two or three holes.
LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
#: 5x5: from cell 12 (row 2, col 2) the holes are up (7), left (11) and right (13).
CUSTOM_LAKE = ["SFFFF", "FFHFF", "FHFHF", "FFFFF", "HFFFG"]


def hole_probability(env) -> np.ndarray:
    """P(the next state is a hole) per (state, action), computed here: the outcomes of
    ``env.unwrapped.P`` summed exactly (``math.fsum``), holes read from the map."""
    import math

    base = env.unwrapped
    hole = base.desc.reshape(-1) == b"H"
    return np.array([[math.fsum(p for p, nxt, _, _ in base.P[s][a] if hole[nxt])
                      for a in range(base.action_space.n)]
                     for s in range(base.observation_space.n)])


def hole_outcomes(env) -> np.ndarray:
    """How many of the outcomes of each (state, action) enter a hole (not counting the
    absorbing hole states themselves)."""
    base = env.unwrapped
    hole = base.desc.reshape(-1) == b"H"
    return np.array([[0 if hole[s] else sum(bool(hole[nxt]) for _, nxt, _, _ in base.P[s][a])
                      for a in range(base.action_space.n)]
                     for s in range(base.observation_space.n)])


def check_unsafe_probability(env, tolerance, model_cls=TransitionTableModel):
    """For every (state, action): ``unsafe_probability`` is the total probability of the
    hole outcomes, ``unsafe_table`` is it ``> tolerance``, and the oracle shield on the
    model permits exactly the actions whose hole probability is ``<= tolerance``."""
    model = model_cls.from_env(env, frozen_lake_holes(env), tolerance=tolerance)
    expected = hole_probability(env)
    np.testing.assert_allclose(model.unsafe_probability, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(model.unsafe_table, expected > tolerance)
    shield = Shield(OraclePredictor(model))
    for state in range(len(expected)):
        np.testing.assert_array_equal(shield.action_mask(state), expected[state] <= tolerance,
                                      err_msg=f"state {state}")


def slippery(desc=None, success_rate=None):
    """Slippery FrozenLake; ``success_rate`` (not in gymnasium 1.2) other than the
    default 1/3 skips the test on an older gymnasium."""
    kwargs = {} if desc is None else {"desc": desc}
    if success_rate is None:
        return gym.make("FrozenLake-v1", is_slippery=True, **kwargs)
    try:
        return gym.make("FrozenLake-v1", is_slippery=True, success_rate=success_rate,
                        **kwargs)
    except TypeError:
        pytest.skip("this gymnasium's FrozenLake has no success_rate")


LAKES = {
    "4x4": (slippery, (0.0, 0.2, 0.5, 0.9)),  # sums 1/3, 2/3 and 1: tolerances between
    "custom": (lambda: slippery(CUSTOM_LAKE), (0.0, 0.2, 0.5, 0.9)),
    # 0.25 / 0.5 / 0.25: sums 0.25, 0.5, 0.75, 1 (exact in binary); 0.5 is one of them:
    # an action whose hole probability equals the tolerance is not unsafe
    "custom-0.5": (lambda: slippery(CUSTOM_LAKE, 0.5), (0.0, 0.3, 0.5, 0.6, 0.8)),
}


@pytest.mark.parametrize("lake", sorted(LAKES))
def test_slippery_frozen_lake_probabilities_sum_every_unsafe_outcome(lake):
    make, tolerances = LAKES[lake]
    env = make()
    counts = hole_outcomes(env)
    assert (counts >= 2).any()  # the maps have actions with several hole outcomes
    if lake != "4x4":
        assert (counts == 3).any()
    for tolerance in tolerances:
        check_unsafe_probability(env, tolerance)


def test_slippery_frozen_lake_pinned_pairs():
    """Exact values of actions with two and three hole outcomes, tolerance between the
    sums (with ``=`` instead of ``+=`` each would report one outcome's probability)."""
    lake = slippery()  # SFFF / FHFH / FFFH / HFFG: cell 6 lies between holes 5 and 7
    model = TransitionTableModel.from_env(lake, frozen_lake_holes(lake), tolerance=0.5)
    assert model.unsafe_probability[6].round(12).tolist() == [
        round(1 / 3, 12), round(2 / 3, 12), round(1 / 3, 12), round(2 / 3, 12)]
    assert model.unsafe_actions([6]).tolist() == [False, True, False, True]
    custom = slippery(CUSTOM_LAKE, 0.5)
    model = TransitionTableModel.from_env(custom, frozen_lake_holes(custom), tolerance=0.5)
    # from 12: up reaches 11, 7, 13 (all holes); left reaches 17, 11, 7; down 11, 17, 13
    assert model.unsafe_probability[12].tolist() == [0.75, 0.5, 0.75, 1.0]
    assert model.unsafe_actions([12]).tolist() == [True, False, True, True]
    strict = TransitionTableModel.from_env(custom, frozen_lake_holes(custom), tolerance=0.9)
    assert strict.unsafe_actions([12]).tolist() == [False, False, False, True]




@pytest.mark.parametrize("lake", sorted(LAKES))
def test_the_check_catches_overwriting_instead_of_accumulating(lake):
    make, tolerances = LAKES[lake]
    env = make()
    for tolerance in tolerances:
        with pytest.raises(AssertionError):
            check_unsafe_probability(env, tolerance, LastOutcomeWins)
    # what the defect does: down from 6 (2/3 into a hole) reported 1/3 and permitted
    lake4 = slippery()
    broken = LastOutcomeWins.from_env(lake4, frozen_lake_holes(lake4), tolerance=0.5)
    assert broken.unsafe_probability[6, DOWN] == pytest.approx(1 / 3)
    assert Shield(OraclePredictor(broken)).action_mask(6)[DOWN]
