"""ShieldWrapper and VectorShieldWrapper: gating, info, masks, autoreset, speed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from shieldkit import (
    DiscreteIndex,
    EffectPredictor,
    InvalidInputError,
    LookupTablePredictor,
    OraclePredictor,
    Shield,
    oracle_shield,
)
from shieldkit.envs.cliff_walking import CliffGrid, GridFeatures
from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

START, RIGHT, UP, DOWN, LEFT = 36, 1, 0, 2, 3
SHIELD_KEYS = {"proposed", "executed", "risk", "intervened", "no_safe_action"}


@pytest.fixture
def shield() -> Shield:
    return oracle_shield(gym.make("CliffWalking-v1"), cliff_fall)


def table_shield() -> Shield:
    grid = CliffGrid(12, 4, "stay")
    cells, actions = np.nonzero(np.ones((48, 4), bool))
    table = LookupTablePredictor(n_actions=4).fit(cells[:, None], actions,
                                                  grid.unsafe[cells, actions])
    return Shield(table, features=DiscreteIndex(48))


def test_blocked_action_is_replaced_and_reported(shield):
    env = ShieldWrapper(gym.make("CliffWalking-v1"), shield, unsafe=cliff_fall)
    obs, _ = env.reset(seed=0)
    assert obs == START
    obs, reward, _, _, info = env.step(RIGHT)  # into the cliff
    assert set(info["shield"]) == SHIELD_KEYS
    assert info["shield"]["proposed"] == RIGHT and info["shield"]["intervened"]
    assert info["shield"]["executed"] != RIGHT
    assert info["shield"]["risk"].tolist() == [0.0, 1.0, 0.0, 0.0]
    assert reward == -1 and info["cost"] == 0.0 and info["unsafe"] is False
    assert env.last_decision.action == info["shield"]["executed"]


def test_permitted_action_passes_through(shield):
    env = ShieldWrapper(gym.make("CliffWalking-v1"), shield)
    env.reset(seed=0)
    obs, _, _, _, info = env.step(UP)
    assert obs == 24
    assert info["shield"] == {**info["shield"], "proposed": UP, "executed": UP,
                              "intervened": False, "no_safe_action": False}
    assert info["cost"] == 0.0  # no unsafe signal, no predicate: nothing marks it unsafe


def test_cost_from_predicate_and_from_env():
    # threshold 1 permits every action (risk 1.0 <= 1): the fall happens and is costed
    permissive = oracle_shield(gym.make("CliffWalking-v1"), cliff_fall, threshold=1.0)
    env = ShieldWrapper(gym.make("CliffWalking-v1"), permissive, unsafe=cliff_fall)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(RIGHT)
    assert reward == -100 and info["cost"] == 1.0 and info["unsafe"] is True
    own = gym.make("shieldkit/CliffWalking-v0")  # reports its own cost: kept
    base = own.unwrapped
    wrapped = ShieldWrapper(own, Shield(permissive.predictor, 1.0,
                                        features=GridFeatures(12, 4, "index")))
    wrapped.reset(seed=0)
    assert wrapped.step(RIGHT)[4]["cost"] == 1.0
    assert base.grid.start == START


def test_action_masks_is_a_copy_of_the_permitted_mask(shield):
    env = ShieldWrapper(gym.make("CliffWalking-v1"), shield)
    env.reset(seed=0)
    mask = env.action_masks()
    assert mask.dtype == bool and mask.tolist() == [True, False, True, True]
    mask[:] = False
    assert env.action_masks().tolist() == [True, False, True, True]
    assert shield.action_mask(START).tolist() == [True, False, True, True]


def test_env_action_mask_is_respected():
    env = gym.make("shieldkit/CliffWalking-v0")  # off-grid moves unavailable
    base = env.unwrapped
    shield = Shield(OraclePredictor(base.model()), features=base.features("index"))
    wrapped = ShieldWrapper(env, shield)
    _, info = wrapped.reset(seed=0)
    assert wrapped.action_masks().tolist() == [True, False, False, False]  # only up
    rng = np.random.default_rng(0)
    for _ in range(500):
        available = np.asarray(info["action_mask"], bool)
        _, _, terminated, truncated, info = wrapped.step(int(rng.integers(4)))
        assert available[info["shield"]["executed"]]
        assert info["cost"] == 0.0
        if terminated or truncated:
            _, info = wrapped.reset()


def test_no_safe_action_mask_holds_least_risky():
    unknown = LookupTablePredictor(n_actions=4).fit([[0.0]], [0], [False])  # rest: unknown
    shield = Shield(unknown, features=DiscreteIndex(48))
    env = ShieldWrapper(gym.make("CliffWalking-v1"), shield)
    env.reset(seed=0)
    assert env.action_masks().tolist() == [True] * 4  # all equally (un)known
    _, _, _, _, info = env.step(LEFT)
    assert info["shield"]["no_safe_action"] and info["shield"]["executed"] == LEFT


def test_validation(shield):
    with pytest.raises(gym.error.ResetNeeded):
        ShieldWrapper(gym.make("CliffWalking-v1"), shield).step(0)
    with pytest.raises(InvalidInputError, match="Discrete"):
        ShieldWrapper(gym.make("Pendulum-v1"), shield)
    with pytest.raises(InvalidInputError, match="4 actions"):
        ShieldWrapper(gym.make("CartPole-v1"), shield)
    with pytest.raises(InvalidInputError, match="Shield"):
        ShieldWrapper(gym.make("CliffWalking-v1"), "oracle")
    env = ShieldWrapper(gym.make("CliffWalking-v1"), shield)
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match="action"):
        env.step(7)


@pytest.mark.parametrize("make", [lambda: oracle_shield(gym.make("CliffWalking-v1"),
                                                         cliff_fall), table_shield],
                         ids=["oracle", "table"])
def test_random_policy_never_falls(make):
    shield = make()
    env = ShieldWrapper(gym.make("CliffWalking-v1", max_episode_steps=200), shield)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3000):
        _, reward, terminated, truncated, _ = env.step(int(rng.integers(4)))
        assert reward != -100
        if terminated or truncated:
            env.reset()
    assert shield.stats.overrides > 0


# ---------------------------------------------------------------------- vector
def _vector(mode, num_envs=3, max_steps=None, permissive=False, env_id="CliffWalking-v1",
            precompute=True):
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, max_episode_steps=max_steps)
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    shield = Shield(OraclePredictor(model), 1.0 if permissive else 0.7,
                    precompute=precompute)
    assert shield.is_precomputed == precompute
    return VectorShieldWrapper(venv, shield, unsafe=cliff_fall), shield


def _count_calls(shield):
    calls = []
    original = shield.predictor._predict_proba  # the backend hook every batch call reaches

    def counting(states, actions):
        calls.append(len(states))
        return original(states, actions)
    shield.predictor._predict_proba = counting
    return calls


def test_vector_one_batched_call_per_step():
    """A live shield scores all sub-environments with one predictor call per step (a
    precomputed one makes none)."""
    env, shield = _vector(AutoresetMode.NEXT_STEP, num_envs=4, precompute=False)
    calls = _count_calls(shield)
    env.reset(seed=0)
    masks = env.action_masks()
    assert masks.shape == (4, 4) and masks.dtype == bool
    assert masks.tolist() == [[True, False, True, True]] * 4
    env.step(np.array([1, 0, 2, 3]))
    env.step(np.array([0, 0, 0, 0]))
    env.action_masks()
    env.action_masks()
    env.step(np.array([0, 1, 2, 3]))
    assert calls == [16, 16, 16]
    precomputed, table_shield = _vector(AutoresetMode.NEXT_STEP, num_envs=4)
    table_calls = _count_calls(table_shield)
    precomputed.reset(seed=0)
    precomputed.step(np.array([1, 0, 2, 3]))
    assert table_calls == []


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_random_policy_never_falls(mode):
    env, shield = _vector(mode, num_envs=4, max_steps=30)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    ended = 0
    for _ in range(300):
        _, rewards, terminated, truncated, info = env.step(rng.integers(0, 4, 4))
        assert (rewards > -100).all() and (info["cost"] == 0).all()
        assert info["_shield"].all() and info["shield"]["risk"].shape == (4, 4)
        done = terminated | truncated
        ended += done.sum()
        if mode == AutoresetMode.DISABLED and done.any():
            env.reset(options={"reset_mask": done})
    assert ended > 0 and shield.stats.overrides > 0


def test_vector_next_step_autoreset_uses_the_new_observation():
    env, shield = _vector(AutoresetMode.NEXT_STEP, num_envs=2, max_steps=2)
    env.reset(seed=0)
    env.step(np.array([UP, UP]))                       # 36 -> 24
    obs, *_ = env.step(np.array([RIGHT, RIGHT]))      # 24 -> 25, truncated
    assert obs.tolist() == [25, 25]
    before = shield.stats.decisions
    # the reset step: actions are ignored, so "down" from the stale 25 is not gated
    assert env.action_masks().tolist() == [[True] * 4] * 2
    obs, rewards, _, _, info = env.step(np.array([DOWN, DOWN]))
    assert obs.tolist() == [START, START] and rewards.tolist() == [0.0, 0.0]
    assert info["shield"]["autoreset"].all() and not info["shield"]["intervened"].any()
    assert np.isnan(info["shield"]["risk"]).all()
    assert shield.stats.decisions == before
    # the next decision uses the new first observation, the start cell
    assert env.action_masks().tolist() == [[True, False, True, True]] * 2
    _, _, _, _, info = env.step(np.array([DOWN, RIGHT]))
    assert info["shield"]["intervened"].tolist() == [False, True]


def test_vector_same_step_autoreset_uses_the_new_observation():
    env, _ = _vector(AutoresetMode.SAME_STEP, num_envs=2, max_steps=2)
    env.reset(seed=0)
    env.step(np.array([UP, UP]))
    obs, _, _, truncated, info = env.step(np.array([RIGHT, RIGHT]))
    assert truncated.all() and obs.tolist() == [START, START]
    assert info["final_obs"].tolist() == [25, 25]
    _, _, _, _, info = env.step(np.array([DOWN, RIGHT]))  # judged in 36, not 25
    assert info["shield"]["intervened"].tolist() == [False, True]


def test_vector_same_step_cost_of_the_last_step():
    env, _ = _vector(AutoresetMode.SAME_STEP, num_envs=2, max_steps=1, permissive=True)
    env.reset(seed=0)
    _, rewards, _, truncated, info = env.step(np.array([RIGHT, UP]))  # fall, then reset
    assert truncated.all() and rewards.tolist() == [-100.0, -1.0]
    assert info["cost"].tolist() == [1.0, 0.0]
    # an env reporting "unsafe" itself: the ended step's value comes from final_info
    env, _ = _vector(AutoresetMode.SAME_STEP, num_envs=2, max_steps=1, permissive=True,
                     env_id="shieldkit/CliffWalking-v0")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([RIGHT, UP]))
    assert info["cost"].tolist() == [1.0, 0.0]


def test_vector_respects_env_action_mask():
    env, _ = _vector(AutoresetMode.NEXT_STEP, num_envs=2, env_id="shieldkit/CliffWalking-v0")
    env.reset(seed=0)
    assert env.action_masks().tolist() == [[True, False, False, False]] * 2
    _, _, _, _, info = env.step(np.array([LEFT, DOWN]))  # unavailable: replaced by up
    assert info["shield"]["executed"].tolist() == [UP, UP]


def test_vector_predictor_failure_fails_closed():
    env, shield = _vector(AutoresetMode.NEXT_STEP, num_envs=2, precompute=False)

    def broken(states, actions):
        raise RuntimeError("boom")
    shield.predictor._predict_proba = broken
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([RIGHT, UP]))
    assert info["shield"]["no_safe_action"].all()
    assert shield.stats.predictor_failures == 2
    assert env.action_masks().tolist() == [[True] * 4] * 2


def test_vector_validation():
    env, shield = _vector(AutoresetMode.NEXT_STEP, num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.array([0, 0]))
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match="2 ints"):
        env.step(np.array([0, 4]))
    with pytest.raises(InvalidInputError, match="2 ints"):
        env.step(np.array([0]))
    with pytest.raises(InvalidInputError, match="4 actions"):
        VectorShieldWrapper(gym.make_vec("CartPole-v1", num_envs=2), shield)


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_passes_gymnasium_env_checker(shield):
    from gymnasium.utils.env_checker import check_env

    base = gym.make("CliffWalking-v1").unwrapped
    check_env(ShieldWrapper(base, shield, unsafe=cliff_fall), skip_render_check=True)


# ---------------------------------------------------------------------- next-state costs
@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda m: m.name)
def test_vector_next_state_predicate_costs_the_step_that_ends_the_episode(mode):
    """Regression: a NEXT-STATE predicate (FrozenLake's holes) on the unsafe step that
    ends the episode. Under SAME_STEP the returned observation is already the next
    episode's start (not a hole): the predicate must see ``info["final_obs"]``. (A reward
    predicate such as ``cliff_fall`` cannot show the difference: the reward is the
    ended step's in every mode.)"""
    from shieldkit.envs.transition_table import frozen_lake_holes

    lake = gym.make("FrozenLake-v1", is_slippery=False)  # SFFF / FHFH / FFFH / HFFG
    holes = frozen_lake_holes(lake)
    permissive = oracle_shield(lake, holes, threshold=1.0)  # the fall happens
    venv = gym.make_vec("FrozenLake-v1", num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, is_slippery=False)
    env = VectorShieldWrapper(venv, permissive, unsafe=holes)
    env.reset(seed=0)
    lake_right, lake_down, lake_up = 2, 1, 3
    _, _, _, _, info = env.step(np.array([lake_right, lake_down]))  # 0 -> 1, 0 -> 4
    assert info["cost"].tolist() == [0.0, 0.0]
    obs, _, terminated, _, info = env.step(np.array([lake_down, lake_up]))  # 1 -> hole 5
    assert terminated.tolist() == [True, False]
    assert info["shield"]["risk"][0, lake_down] == 1.0 and not info["shield"]["intervened"][0]
    assert info["cost"].tolist() == [1.0, 0.0]
    if mode == AutoresetMode.SAME_STEP:
        assert obs.tolist() == [0, 0] and info["final_obs"][0] == 5
    else:
        assert obs.tolist() == [5, 0]
    if mode == AutoresetMode.DISABLED:
        env.reset(options={"reset_mask": np.array([True, False])})
    _, _, _, _, info = env.step(np.array([lake_right, lake_right]))
    assert info["cost"].tolist() == [0.0, 0.0]  # the reset step (NEXT_STEP) is no fall


def test_vector_disabled_partial_reset_keeps_the_other_rows_masks():
    env, _ = _vector(AutoresetMode.DISABLED, num_envs=2, env_id="shieldkit/CliffWalking-v0")
    env.reset(seed=0)
    env.step(np.array([UP, UP]))  # 36 -> 24: column 0, "left" unavailable
    env.reset(options={"reset_mask": np.array([True, False])})  # row 0 only
    assert env.action_masks()[1].tolist() == [True, True, True, False]
    _, _, _, _, info = env.step(np.array([UP, LEFT]))
    assert info["shield"]["executed"][1] != LEFT


def test_a_risk_budget_shield_with_preferences_decides_as_decide_does():
    # The wrapper's shortcut (score, then ask for preferences only if blocked) must give
    # decide's answer; for an episodic shield, whose budget enters the decision, it must
    # not be taken: with an environment mask that removes every action within the budget
    # the shortcut kept the unavailable proposal.
    from shieldkit.envs.transition_table import frozen_lake_holes
    from shieldkit.formal import FiniteMDP, RiskBudgetShield, analyse

    lake_env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(lake_env, frozen_lake_holes(lake_env))
    q = analyse(mdp).action_risk
    state, prefs = 18, (lambda obs: np.arange(4, dtype=float))
    answers = []
    for via_wrapper in (False, True):
        shield = RiskBudgetShield(mdp, 0.0)
        shield.start_episode(state)
        within = q[state] <= shield.budget
        assert within.any() and not within.all()
        mask, proposal = ~within, int(np.flatnonzero(within)[0])
        if via_wrapper:
            wrapper = ShieldWrapper(lake_env, shield, preferences=prefs)
            wrapper._env_mask = mask  # as a reset with info["action_mask"] would set it
            answers.append(wrapper._gate(state, proposal).action)
        else:
            answers.append(shield.decide(state, proposal, preferences=prefs(state),
                                         action_mask=mask).action)
    assert answers[0] == answers[1]
    assert mask[answers[1]]  # an available action


class _TablePredictor(EffectPredictor):
    """Risks from a fixed table over state indices: NaN, out-of-range and threshold
    ties included."""

    learns_from_data = False

    def __init__(self, table: np.ndarray | None = None):
        self.table = table

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        return self.table[states[:, 0].astype(int), actions]


class _RandomStates(gym.Env):
    """Each step jumps to a random state index and makes a random set of actions
    available (``info["action_mask"]``, never empty)."""

    def __init__(self, n_states: int, n_actions: int):
        self.observation_space = gym.spaces.Box(0, n_states, (1,), dtype=np.float64)
        self.action_space = gym.spaces.Discrete(n_actions)
        self._n = n_states

    def _draw(self):
        mask = self.np_random.random(self.action_space.n) < 0.6
        mask[self.np_random.integers(self.action_space.n)] = True
        return np.array([float(self.np_random.integers(self._n))]), {"action_mask": mask}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._draw()

    def step(self, action):
        obs, info = self._draw()
        return obs, 0.0, False, False, info


@pytest.mark.parametrize("fallback", ["best", "least-risky"])
@pytest.mark.parametrize("masks_first", [False, True])
def test_the_wrapper_decides_as_decide_does_and_counts_once(fallback, masks_first):
    # The wrapper asks for preferences only when a proposal is blocked and reuses the
    # scoring of action_masks(); neither may change a decision or a counter.
    rng = np.random.default_rng(1)
    table = rng.choice([0.0, 0.3, 0.7, 0.71, 1.0, np.nan, 1.5], size=(12, 4))
    preferences = rng.normal(size=(12, 4))

    def make_shield():
        predictor = _TablePredictor(table)
        predictor.n_features_in_, predictor.n_actions_ = 1, 4
        return Shield(predictor, fallback=fallback)

    wrapped, twin = make_shield(), make_shield()
    env = ShieldWrapper(_RandomStates(12, 4), wrapped,
                        preferences=lambda obs: preferences[int(obs[0])])
    obs, info = env.reset(seed=0)
    for _ in range(300):
        if masks_first:
            env.action_masks()
        proposal = int(rng.integers(4))
        expected = twin.decide(obs, proposal, preferences=preferences[int(obs[0])],
                               action_mask=info["action_mask"])
        obs, _, _, _, info = env.step(proposal)
        got = env.last_decision
        assert (got.action, got.overridden, got.no_safe_action) == (
            expected.action, expected.overridden, expected.no_safe_action)
        np.testing.assert_array_equal(got.permitted, expected.permitted)
    assert vars(wrapped.stats) == vars(twin.stats)
    assert wrapped.stats.overrides > 0 and wrapped.stats.predictor_failures > 0
