"""FiniteMDP: its builders, its sinks and its validation."""

from __future__ import annotations

import warnings
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import scipy.sparse as sp

from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.formal import FiniteMDP, winning_region

# A 3-state, 2-action table: s0 -a0-> s1, s0 -a1-> s0 / s2 (half each), s1 -> s2 (both),
# s2 -> s2 (both).
P = np.zeros((3, 2, 3))
P[0, 0, 1] = 1.0
P[0, 1, 0] = P[0, 1, 2] = 0.5
P[1, :, 2] = 1.0
P[2, :, 2] = 1.0


def expected_outcomes(env, unsafe=None) -> list[list[dict[int, float]]]:
    """P(column | s, a) from the toy-text table itself: FAIL (n) if ``unsafe`` says so,
    else DONE (n + 1) if terminated, else the next state."""
    table = env.unwrapped.P
    n = len(table)
    out = []
    for s in range(n):
        row = []
        for a in range(len(table[s])):
            probs: dict[int, float] = {}
            for p, s2, reward, terminated in table[s][a]:
                if unsafe is not None and unsafe(s, a, s2, reward):
                    col = n
                elif terminated:
                    col = n + 1
                else:
                    col = int(s2)
                if p:
                    probs[col] = probs.get(col, 0.0) + p
            row.append(probs)
        out.append(row)
    return out


def assert_matches(mdp: FiniteMDP, expected: list[list[dict[int, float]]]) -> None:
    for s, row in enumerate(expected):
        for a, probs in enumerate(row):
            got = mdp.successors(s, a)
            assert got.keys() == probs.keys(), (s, a, got, probs)
            for col, p in probs.items():
                assert got[col] == pytest.approx(p, abs=1e-12), (s, a, col)


# --------------------------------------------------------------------------- from_arrays
def test_dense_and_sparse_arrays_give_the_same_mdp():
    dense = FiniteMDP.from_arrays(P)
    sparse = FiniteMDP.from_arrays(sp.csr_matrix(P.reshape(6, 3)))
    assert (dense.n_states, dense.n_actions) == (sparse.n_states, sparse.n_actions) == (3, 2)
    assert (dense.transitions != sparse.transitions).nnz == 0
    assert dense.transitions.shape == (6, 5)
    assert dense.successors(0, 1) == {0: 0.5, 2: 0.5}
    assert dense.fail == 3 and dense.done == 4 and dense.row(2, 1) == 5
    assert dense.available.all() and not dense.unsafe_states.any() and dense.initial is None
    assert repr(dense) == "FiniteMDP(n_states=3, n_actions=2, outcomes=7, unsafe_states=0)"


def test_unsafe_states_are_routed_to_fail():
    mdp = FiniteMDP.from_arrays(P, unsafe_states=[False, False, True])
    assert mdp.successors(0, 1) == {0: 0.5, 3: 0.5}
    assert mdp.successors(1, 0) == {3: 1.0}
    np.testing.assert_array_equal(mdp.one_step_risk(), [[0, 0.5], [1, 1], [1, 1]])
    assert mdp.unsafe_states.tolist() == [False, False, True]


@pytest.mark.parametrize("kind", ["dense", "sparse"])
def test_unsafe_transitions_are_routed_to_fail(kind):
    """A fall that returns to the start: the outcome, not the state, is unsafe."""
    flags = np.zeros_like(P, dtype=bool)
    flags[0, 1, 0] = True  # s0 -a1-> s0 is a fall
    transitions, unsafe = P, flags
    if kind == "sparse":
        transitions, unsafe = sp.csr_matrix(P.reshape(6, 3)), sp.csr_matrix(flags.reshape(6, 3))
    mdp = FiniteMDP.from_arrays(transitions, unsafe_transitions=unsafe)
    assert mdp.successors(0, 1) == {2: 0.5, 3: 0.5}
    assert mdp.successors(0, 0) == {1: 1.0}  # entering s0 otherwise is fine
    assert not mdp.unsafe_states.any()


def test_terminal_states_end_the_episode_safely_unless_unsafe():
    mdp = FiniteMDP.from_arrays(P, terminal_states=[False, False, True])
    assert mdp.successors(0, 1) == {0: 0.5, 4: 0.5}
    assert mdp.successors(2, 0) == {4: 1.0}
    both = FiniteMDP.from_arrays(P, [False, False, True], terminal_states=[False, True, True])
    assert both.successors(0, 0) == {4: 1.0}  # terminal s1
    assert both.successors(1, 0) == {3: 1.0}  # terminal and unsafe s2: failure
    flags = np.zeros_like(P, dtype=bool)
    flags[0, 0, 1] = True
    fall = FiniteMDP.from_arrays(P, unsafe_transitions=flags,
                                 terminal_states=[False, True, False])
    assert fall.successors(0, 0) == {3: 1.0}  # an unsafe step into a terminal state


def test_from_outcomes_adds_repeated_triples_and_excludes_empty_rows():
    mdp = FiniteMDP.from_outcomes(2, 2, [0, 0, 0, 2], [1, 1, 2, 3], [0.25, 0.25, 0.5, 1.0])
    assert mdp.successors(0, 0) == {1: 0.5, 2: 0.5}
    assert mdp.available.tolist() == [[True, False], [True, False]]  # no outcomes: unavailable
    available = FiniteMDP.from_outcomes(2, 2, [0, 1, 2], [3, 3, 3], np.ones(3),
                                        available=[[True, False], [True, True]])
    assert available.available.tolist() == [[True, False], [True, False]]


def test_arrays_are_read_only_and_initial_is_kept():
    mdp = FiniteMDP.from_arrays(P, initial=[0.5, 0.5, 0.0])
    assert mdp.initial.tolist() == [0.5, 0.5, 0.0]
    for array in (mdp.available, mdp.unsafe_states, mdp.initial):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0


def test_direct_construction_accepts_a_sparse_matrix():
    mdp = FiniteMDP.from_arrays(P)
    again = FiniteMDP(3, 2, mdp.transitions.tocoo(), np.ones((3, 2), bool), np.zeros(3, bool))
    assert (again.transitions != mdp.transitions).nnz == 0
    assert sp.issparse(again.transitions) and again.transitions.format == "csr"


# --------------------------------------------------------------------------- Gymnasium
@pytest.mark.parametrize("slippery", [False, True], ids=["deterministic", "slippery"])
def test_cliff_walking(slippery):
    env = gym.make("CliffWalking-v1", is_slippery=slippery)
    mdp = FiniteMDP.from_gymnasium(env, cliff_fall)
    assert (mdp.n_states, mdp.n_actions) == (48, 4)
    assert_matches(mdp, expected_outcomes(env, cliff_fall))
    assert mdp.initial[36] == 1.0 and mdp.initial.sum() == 1.0
    if not slippery:
        assert mdp.successors(35, 2) == {mdp.done: 1.0}  # down into the goal
        assert mdp.successors(36, 1) == {mdp.fail: 1.0}  # right into the cliff
    risk = mdp.one_step_risk()
    if slippery:
        # from the start "up" slips right into the cliff with probability 1/3
        np.testing.assert_allclose(risk[36], [1 / 3, 1 / 3, 1 / 3, 0.0])
        assert winning_region(mdp).sum() == 38
    else:
        np.testing.assert_array_equal(risk, CliffGrid(12, 4, "stay").unsafe.astype(float))
        assert winning_region(mdp).all()


@pytest.mark.parametrize(("kwargs", "size"), [
    ({"map_name": "4x4", "is_slippery": False}, 16),
    ({"map_name": "4x4", "is_slippery": True}, 16),
    ({"map_name": "8x8", "is_slippery": False}, 64),
    ({"map_name": "8x8", "is_slippery": True}, 64),
    ({"desc": ["SFH", "FFF", "HFG"], "is_slippery": True}, 9),
], ids=["4x4", "4x4-slippery", "8x8", "8x8-slippery", "custom-desc"])
def test_frozen_lake(kwargs, size):
    env = gym.make("FrozenLake-v1", **kwargs)
    unsafe = frozen_lake_holes(env)
    mdp = FiniteMDP.from_gymnasium(env, unsafe)
    assert (mdp.n_states, mdp.n_actions) == (size, 4)
    assert_matches(mdp, expected_outcomes(env, unsafe))
    desc = np.asarray(env.unwrapped.desc).reshape(-1)
    holes, goal = desc == b"H", int(np.flatnonzero(desc == b"G")[0])
    assert mdp.initial[0] == 1.0
    into_goal = mdp.transitions[:, mdp.done].toarray().ravel() > 0
    into_hole = mdp.transitions[:, mdp.fail].toarray().ravel() > 0
    assert into_goal.any() and into_hole.any()
    assert (mdp.transitions[:, goal].nnz == 0) and (mdp.transitions[:, :size][:, holes].nnz
                                                     == 0)


def test_frozen_lake_8x8_slippery_has_28_winning_states():
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    region = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env)).winning_region()
    assert region.shape == (64,) and region.sum() == 28 and region[0]


def test_custom_lake_whose_start_is_not_winning():
    env = gym.make("FrozenLake-v1", desc=["SH", "HG"], is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    assert not mdp.winning_region()[0]


def test_frozen_lake_with_unsafe_states_instead_of_a_predicate():
    """The docstring: ``unsafe_states``, "States whose entry is failure". From state 1,
    "down" enters hole 5: expected one-step risk 1.0, got 0.0."""
    env = gym.make("FrozenLake-v1", is_slippery=False)
    holes = np.asarray(env.unwrapped.desc).reshape(-1) == b"H"
    by_states = FiniteMDP.from_gymnasium(env, unsafe_states=holes)
    by_predicate = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    assert by_predicate.one_step_risk()[1, 1] == 1.0
    assert by_states.one_step_risk()[1, 1] == 1.0  # got 0.0: {17 (DONE): 1.0}


def _taxi() -> gym.Env:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return gym.make("Taxi-v3")
        except gym.error.DeprecatedEnv:  # Gymnasium >= 1.3 has Taxi-v4 only
            return gym.make("Taxi-v4")


def test_taxi():
    env = _taxi()

    def illegal(state, action, next_state, reward):
        return reward == -10  # an illegal pick-up or drop-off

    mdp = FiniteMDP.from_gymnasium(env, illegal)
    assert (mdp.n_states, mdp.n_actions) == (500, 6)
    assert_matches(mdp, expected_outcomes(env, illegal))
    risk = mdp.one_step_risk()
    assert set(np.unique(risk).tolist()) == {0.0, 1.0}
    assert not risk[:, :4].any() and risk[:, 4:].any()  # only pick-up and drop-off
    assert mdp.initial.sum() == pytest.approx(1.0) and (mdp.initial > 0).sum() > 1
    plain = FiniteMDP.from_gymnasium(env)
    assert not plain.one_step_risk().any()
    assert plain.transitions[:, plain.done].nnz > 0  # a legal drop-off ends the episode


def test_wrapped_env_and_env_without_a_table():
    env = gym.make("CliffWalking-v1")  # TimeLimit, OrderEnforcing, ... around the table
    assert (FiniteMDP.from_gymnasium(env, cliff_fall).transitions
            != FiniteMDP.from_gymnasium(env.unwrapped, cliff_fall).transitions).nnz == 0
    with pytest.raises(InvalidInputError, match=r"env == .*CartPole.* has no transition"):
        FiniteMDP.from_gymnasium(gym.make("CartPole-v1"))


# --------------------------------------------------------------------------- CliffGrid
def test_from_cliff_grid_blocked():
    grid = CliffGrid(6, 4, "blocked")
    mdp = FiniteMDP.from_cliff_grid(grid)
    assert (mdp.n_states, mdp.n_actions) == (24, 4)
    np.testing.assert_array_equal(mdp.available, grid.available)
    np.testing.assert_array_equal(mdp.one_step_risk(), grid.unsafe.astype(float))
    assert mdp.initial[grid.start] == 1.0
    for cell in range(24):
        for action in range(4):
            expected = (mdp.fail if grid.unsafe[cell, action] else
                        mdp.done if grid.terminal[cell, action] else
                        int(grid.next_cell[cell, action]))
            assert mdp.successors(cell, action) == {expected: 1.0}


def test_from_cliff_grid_stay_is_gymnasiums_cliff_walking():
    grid_mdp = FiniteMDP.from_cliff_grid(CliffGrid(12, 4, "stay"))
    gym_mdp = FiniteMDP.from_gymnasium(gym.make("CliffWalking-v1"), cliff_fall)
    assert (grid_mdp.transitions != gym_mdp.transitions).nnz == 0
    np.testing.assert_array_equal(grid_mdp.initial, gym_mdp.initial)


# --------------------------------------------------------------------------- validation
def _bad_probabilities(value: float) -> np.ndarray:
    table = P.copy()
    table[0, 0, 0], table[0, 0, 1] = value, 1.0 - value if np.isfinite(value) else 1.0
    return table


@pytest.mark.parametrize(("build", "fragments"), [
    pytest.param(lambda: FiniteMDP.from_arrays(np.zeros((3, 3))),
                 ["transitions", "(3, 3)"], id="transitions-2d"),
    pytest.param(lambda: FiniteMDP.from_arrays(np.zeros((3, 2, 4))),
                 ["transitions", "(3, 2, 4)"], id="transitions-not-square"),
    pytest.param(lambda: FiniteMDP.from_arrays(sp.csr_matrix(np.ones((5, 2)) / 2)),
                 ["transitions", "(5, 2)"], id="sparse-shape"),
    pytest.param(lambda: FiniteMDP.from_arrays(P * 0.5),
                 ["state 0, action 0", "0.5"], id="row-sum"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, unsafe_states=[True, False]),
                 ["unsafe_states", "(2,)"], id="unsafe-states-shape"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, terminal_states=[True]),
                 ["terminal_states", "(1,)"], id="terminal-shape"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, available=np.ones((3, 3))),
                 ["available", "(3, 3)"], id="available-shape"),
    pytest.param(lambda: FiniteMDP.from_outcomes(0, 2, [], [], []),
                 ["n_states == 0"], id="n-states"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2.5, [], [], []),
                 ["n_actions == 2.5"], id="n-actions"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0], [3], [1.0]),
                 ["state 1 has no available action"], id="stuck-state"),
    pytest.param(lambda: FiniteMDP(3, 2, np.zeros((6, 5)), np.ones((3, 2)), np.zeros(3)),
                 ["transitions", "(6, 5)", "sparse"], id="dense-to-constructor"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(object()), ["env == <object"],
                 id="no-table"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1"), unsafe=3),
                 ["unsafe == 3"], id="unsafe-not-callable"),
    pytest.param(lambda: FiniteMDP.from_arrays(_bad_probabilities(-1.0)),
                 ["transitions", "-1"], id="negative-probability"),
    pytest.param(lambda: FiniteMDP.from_arrays(_bad_probabilities(np.nan)),
                 ["transitions", "nan"], id="nan-probability"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, initial=[0.5, 0.6, 0.0]),
                 ["initial", "0.6"], id="initial-not-a-distribution"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0], [7], [1.0]),
                 ["cols", "7"], id="outcome-column-out-of-range"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, unsafe_transitions=np.zeros((3, 2))),
                 ["unsafe_transitions", "(3, 2)"], id="unsafe-transitions-shape"),
])
def test_validation_names_the_argument_and_value(build, fragments):
    with pytest.raises(InvalidInputError) as info:
        build()
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


# --------------------------------------------------------------------------- state sets
def _mdp_with(**kwargs) -> FiniteMDP:
    return FiniteMDP.from_arrays(P, **kwargs)


@pytest.mark.parametrize("given", [
    [False, False, True], np.array([False, False, True]), [2], np.array([2]),
    np.array([2], dtype=np.uint8), (2,), [np.bool_(False), np.bool_(False), np.bool_(True)],
], ids=["bool-list", "bool-array", "index-list", "index-array", "uint8", "tuple",
        "numpy-bools"])
def test_a_state_set_is_a_bool_mask_or_indices(given):
    for name in ("unsafe_states", "terminal_states"):
        mdp = _mdp_with(**{name: given})
        assert mdp.successors(1, 0) == ({3: 1.0} if name == "unsafe_states" else {4: 1.0})
        assert mdp.successors(0, 0) == {1: 1.0}  # state 1 is neither
    assert _mdp_with(unsafe_states=[2]).unsafe_states.tolist() == [False, False, True]
    assert not _mdp_with(unsafe_states=[]).unsafe_states.any()  # no state at all


def test_the_issues_index_list_no_longer_makes_every_state_unsafe():
    """``unsafe_states=[1, 2, 7]`` used to be cast to a bool mask: every state unsafe."""
    grid = FiniteMDP.from_outcomes(8, 1, range(8), [1, 2, 3, 4, 5, 6, 7, 7], np.ones(8),
                                   unsafe_states=[1, 2, 7])
    assert grid.unsafe_states.tolist() == [False, True, True, False, False, False, False,
                                           True]


@pytest.mark.parametrize(("given", "fragments"), [
    ([0.5, 0, 0], ["unsafe_states == [0.5, 0, 0]", "dtype float64", "bool mask of shape "
                   "(3,) or integer state indices in [0, 3)"]),
    (np.array([1.0, 0.0, 0.0]), ["dtype float64"]),
    ([1, 0, 0], ["repeats index 0", "not as a 0/1 mask", "dtype=bool"]),
    (np.array([0, 1, 1]), ["repeats index 1"]),
    ([1, 2, 70], ["holds index 70", "[0, 3)"]),
    ([-1], ["holds index -1"]),
    ([True, 2], ["dtype int64", "neither"]),
    ([True, False], ["bool mask of shape (2,)", "expected (3,)"]),
    ([[True, False, True]], ["shape (1, 3)"]),
    (["a", "b", "c"], ["dtype <U1"]),
    ([[0], [1, 2]], ["is not an array"]),
], ids=["floats", "float-array", "int-mask", "int-mask-array", "out-of-range", "negative",
        "mixed", "short-mask", "2d", "strings", "ragged"])
def test_anything_else_is_rejected_with_a_message(given, fragments):
    for name in ("unsafe_states", "terminal_states"):
        with pytest.raises(InvalidInputError) as info:
            _mdp_with(**{name: given})
        message = str(info.value)
        assert message.startswith(name), message
        for fragment in fragments:
            assert fragment.replace("unsafe_states", name) in message, (fragment, message)
    with pytest.raises(InvalidInputError, match="unsafe_states"):
        FiniteMDP.from_outcomes(3, 2, [0], [1], [1.0], unsafe_states=given)
    with pytest.raises(InvalidInputError, match="unsafe_states"):
        FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1"), unsafe_states=given)


# --------------------------------------------------------------------------- every builder
LAKE = gym.make("FrozenLake-v1", is_slippery=False)


def _lake_with(outcome):
    """FrozenLake's table with P[0][0] replaced by ``[outcome]``."""
    table = {s: dict(actions) for s, actions in LAKE.unwrapped.P.items()}
    table[0] = {**table[0], 0: [outcome]}
    return SimpleNamespace(P=table)


@pytest.mark.parametrize(("build", "fragments"), [
    # from_outcomes
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [4], [0], [1.0]),
                 ["rows contains 4", "[0, 4)"], id="row-out-of-range"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [-1], [0], [1.0]),
                 ["rows contains -1"], id="row-negative"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0.5], [0], [1.0]),
                 ["rows == [0.5]", "integer rows"], id="row-float"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0], [True], [1.0]),
                 ["cols == [True]", "dtype bool"], id="col-bool"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0, 1], [0], [1.0]),
                 ["lengths 2, 1 and 1"], id="lengths"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0], [0], [np.nan]),
                 ["probs contains nan"], id="prob-nan"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0], [0], [-0.5]),
                 ["probs contains -0.5"], id="prob-negative"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [0], [0], ["x"]),
                 ["probs == ['x']"], id="prob-string"),
    pytest.param(lambda: FiniteMDP.from_outcomes(2, 2, [[0]], [[0]], [[1.0]]),
                 ["rows == [[0]]", "shape (1, 1)"], id="rows-2d"),
    pytest.param(lambda: FiniteMDP.from_outcomes(1, 1, [0], [0], [1.0], available=[[1]]),
                 ["available has dtype int64", "expected bool"], id="available-ints"),
    pytest.param(lambda: FiniteMDP.from_outcomes(1, 1, [0], [0], [1.0], initial=[np.nan]),
                 ["initial == [nan]"], id="initial-nan"),
    pytest.param(lambda: FiniteMDP.from_outcomes(1, 1, [0], [0], [1.0], initial=["a"]),
                 ["initial == ['a']", "dtype <U1"], id="initial-string"),
    # from_arrays
    pytest.param(lambda: FiniteMDP.from_arrays(np.full((2, 1, 2), "x")),
                 ["transitions has dtype <U1"], id="transitions-strings"),
    pytest.param(lambda: FiniteMDP.from_arrays(np.zeros((0, 1, 0))),
                 ["transitions has shape (0, 1, 0)"], id="transitions-empty"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, unsafe_transitions=P > 0.4),
                 [], id="unsafe-transitions-bool-ok"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, unsafe_transitions=P),
                 ["unsafe_transitions has dtype float64", "expected bool"],
                 id="unsafe-transitions-floats"),
    pytest.param(lambda: FiniteMDP.from_arrays(sp.csr_matrix(P.reshape(6, 3)),
                                               unsafe_transitions=sp.csr_matrix(P.reshape(6, 3))),
                 ["unsafe_transitions has dtype float64"], id="sparse-flags-floats"),
    pytest.param(lambda: FiniteMDP.from_arrays(sp.csr_matrix(np.full((2, 2), np.nan))),
                 ["transitions holds nan"], id="sparse-nan"),
    pytest.param(lambda: FiniteMDP.from_arrays(P, available=np.ones((3, 2))),
                 ["available has dtype float64"], id="available-floats"),
    # from_gymnasium
    pytest.param(lambda: FiniteMDP.from_gymnasium(SimpleNamespace(P=[])),
                 ["env.unwrapped.P == []", "at least one state"], id="empty-table"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(_lake_with((1.0, 16, 0.0, False))),
                 ["P[0][0] holds next_state == 16", "[0, 16)"], id="next-state-out"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(_lake_with((1.0, 1.5, 0.0, False))),
                 ["next_state == 1.5"], id="next-state-float"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(_lake_with((np.nan, 1, 0.0, False))),
                 ["prob == nan"], id="prob-nan-gym"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(_lake_with((1.0, 1))),
                 ["P[0][0] holds (1.0, 1)", "(prob, next_state, reward, terminated)"],
                 id="short-outcome"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(_lake_with((1.0, 1, "r", False))),
                 ["reward == 'r'"], id="reward-string"),
    pytest.param(lambda: FiniteMDP.from_gymnasium(SimpleNamespace(P={0: {}})),
                 ["at least one state and action"], id="no-actions"),
    # from_cliff_grid
    pytest.param(lambda: FiniteMDP.from_cliff_grid((12, 4)),
                 ["grid == (12, 4)", "CliffGrid"], id="not-a-grid"),
])
def test_every_builder_rejects_bad_input(build, fragments):
    if not fragments:  # a control: the same builder with a good input builds
        assert isinstance(build(), FiniteMDP)
        return
    with pytest.raises(InvalidInputError) as info:
        build()
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))
