"""Cliff Walking: agreement with Gymnasium, the API, the grid model, features, random walks."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shieldkit  # noqa: F401 - registers the ids
from shieldkit.envs import (
    ENV_IDS,
    MAX_EPISODE_STEPS,
    CliffGrid,
    CliffWalkingEnv,
    CliffWalkingModel,
    GridFeatures,
)
from shieldkit.errors import InvalidInputError

CLIFF_IDS = [i for i in ENV_IDS if "CliffWalking" in i]
UP, RIGHT, DOWN, LEFT = range(4)


# --------------------------------------------------------------------------- Gymnasium
def test_stay_walls_agree_with_gymnasium_on_every_state_and_action():
    reference = gym.make("CliffWalking-v1").unwrapped.P
    env = CliffWalkingEnv(12, 4, walls="stay")
    env.reset(seed=0)
    assert env.observation_space.n == len(reference) == 48
    checked = 0
    for state, moves in reference.items():
        for action, outcomes in moves.items():
            [(probability, next_state, reward, terminated)] = outcomes
            assert probability == 1.0
            env.cell = state
            obs, r, term, trunc, info = env.step(action)
            assert (obs, r, term, trunc) == (int(next_state), float(reward), terminated,
                                              False), (state, action)
            assert info["unsafe"] == (reward == -100)
            grid = env.grid
            assert grid.next_cell[state, action] == next_state
            assert grid.reward[state, action] == reward
            assert grid.terminal[state, action] == terminated
            checked += 1
    assert checked == 48 * 4


def test_gymnasium_start_and_goal():
    ours = CliffWalkingEnv(walls="stay")
    theirs = gym.make("CliffWalking-v1")
    assert ours.reset(seed=0)[0] == theirs.reset(seed=0)[0] == 36
    assert ours.grid.goal == 47 and ours.action_space == theirs.action_space


# --------------------------------------------------------------------------- API
@pytest.mark.parametrize("env_id", CLIFF_IDS)
def test_check_env_on_registered_ids(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS == 100
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env reports problems as warnings
        check_env(env.unwrapped)


@pytest.mark.parametrize("kwargs", [{"walls": "stay"}, {"walls": "blocked"},
                                    {"walls": "stay", "render_mode": "ansi"},
                                    {"width": 3, "height": 2}])
def test_check_env_on_variants(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")
        check_env(CliffWalkingEnv(**kwargs))


def test_registered_sizes():
    assert gym.make("shieldkit/CliffWalking-v0").unwrapped.grid.width == 12
    small = gym.make("shieldkit/CliffWalkingControlled-v0").unwrapped.grid
    assert (small.width, small.height, small.walls) == (6, 4, "blocked")


@pytest.mark.parametrize("env_id", CLIFF_IDS)
def test_info_keys_on_reset_and_step(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=1)
    assert set(info) >= {"unsafe", "cost", "action_mask"}
    assert info["unsafe"] is False and info["cost"] == 0.0
    assert info["action_mask"].dtype == np.int8
    assert info["action_mask"].tolist() == [1, 1, 0, 0]  # the start: down and left are walls
    *_, info = env.step(RIGHT)  # into the cliff
    assert info["unsafe"] is True and info["cost"] == 1.0
    assert isinstance(info["unsafe"], bool) and isinstance(info["cost"], float)
    *_, info = env.step(UP)
    assert info["unsafe"] is False and info["cost"] == 0.0
    assert info["action_mask"].tolist() == [1, 1, 1, 0]


def test_truncation_at_100_steps():
    env = gym.make("shieldkit/CliffWalking-v0")
    env.reset(seed=0)
    for step in range(1, 101):
        _, _, terminated, truncated, _ = env.step(UP)  # walking up against the top wall
        assert not terminated
        assert truncated == (step == 100)


def test_cliff_returns_to_start_with_minus_100_and_does_not_terminate():
    env = CliffWalkingEnv()
    env.reset(seed=0)
    env.step(UP)
    env.step(RIGHT)  # now above the first cliff cell
    obs, reward, terminated, truncated, info = env.step(DOWN)
    assert (obs, reward, terminated, truncated) == (36, -100.0, False, False)
    assert info["unsafe"]


def test_goal_terminates():
    env = CliffWalkingEnv(6, 4)
    env.reset(seed=0)
    for action in [UP] + [RIGHT] * 5:
        _, reward, terminated, _, _ = env.step(action)
        assert reward == -1.0 and not terminated
    obs, reward, terminated, _, info = env.step(DOWN)
    assert (obs, reward, terminated) == (23, -1.0, True) and not info["unsafe"]


def test_reset_is_deterministic_and_returns_the_start():
    env = CliffWalkingEnv()
    env.reset(seed=0)
    env.step(UP)
    assert env.reset(seed=5)[0] == env.reset()[0] == 36


def test_invalid_actions_and_arguments():
    env = CliffWalkingEnv()
    env.reset(seed=0)
    for action in (4, -1, 1.5, "up"):
        with pytest.raises(InvalidInputError, match=r"action == .*, must be an int in \[0, 4\)"):
            env.step(action)
    with pytest.raises(InvalidInputError, match="render_mode == 'human'"):
        CliffWalkingEnv(render_mode="human")
    with pytest.raises(InvalidInputError, match=r"walls == 'wrap', must be one of"):
        CliffWalkingEnv(walls="wrap")
    with pytest.raises(InvalidInputError, match="width == 2, must be >= 3"):
        CliffGrid(2, 4)


def test_render_ansi():
    env = CliffWalkingEnv(6, 4, render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "oooooo\noooooo\noooooo\nxCCCCT\n"
    assert CliffWalkingEnv().render() is None


# --------------------------------------------------------------------------- the grid
@pytest.mark.parametrize("width, n_cliff", [(6, 4), (12, 10)])
def test_cliff_cells(width, n_cliff):
    grid = CliffGrid(width, 4)
    cliff = [c for c in range(grid.n_cells) if grid.is_cliff(c)]
    assert len(cliff) == n_cliff
    assert cliff == list(range(grid.start + 1, grid.goal))
    assert grid.start == 3 * width and grid.goal == 4 * width - 1


def test_blocked_walls_mask_moves_off_the_grid():
    grid = CliffGrid(12, 4, "blocked")
    avail = grid.available
    assert avail[0].tolist() == [False, True, True, False]  # top-left corner
    assert avail[11].tolist() == [False, False, True, True]  # top-right corner
    assert avail[36].tolist() == [True, True, False, False]  # start
    assert avail[47].tolist() == [True, False, False, True]  # goal
    assert avail[13].all()  # an inner cell
    assert avail.sum() == 48 * 4 - 2 * 12 - 2 * 4
    assert CliffGrid(12, 4, "stay").available.all()
    assert not avail.flags.writeable


def test_blocked_move_sent_anyway_is_stay_at_minus_1():
    env = CliffWalkingEnv()
    env.reset(seed=0)
    assert env.action_mask().tolist() == [1, 1, 0, 0]
    obs, reward, terminated, _, info = env.step(DOWN)
    assert (obs, reward, terminated, info["unsafe"]) == (36, -1.0, False, False)
    mask = env.action_mask()
    mask[:] = 0
    assert env.action_mask().tolist() == [1, 1, 0, 0]  # a copy


def test_model_is_the_grid():
    model = CliffWalkingModel(6, 4)
    grid = CliffGrid(6, 4)
    for cell in range(grid.n_cells):
        np.testing.assert_array_equal(model.unsafe_actions(np.array([cell])), grid.unsafe[cell])
        for action in range(4):
            assert model.is_unsafe(np.array([float(cell)]), action) == grid.unsafe[cell, action]
    cells = np.repeat(np.arange(24.0), 4)[:, None]
    np.testing.assert_array_equal(model.unsafe_batch(cells, np.tile(np.arange(4), 24)),
                                  grid.unsafe.reshape(-1))
    assert CliffWalkingModel.from_config(model.to_config()).to_config() == model.to_config()
    assert CliffWalkingEnv(6, 4).model().to_config() == model.to_config()


def test_lists_match_tables():
    grid = CliffGrid(6, 4)
    nxt, reward, unsafe, terminal = grid.lists()
    assert nxt == grid.next_cell.tolist() and reward == grid.reward.tolist()
    assert unsafe == grid.unsafe.tolist() and terminal == grid.terminal.tolist()


# --------------------------------------------------------------------------- features
def test_grid_feature_encodings():
    start, top_right, inner = 36, 11, 13  # 12x4
    index = GridFeatures(12, 4, "index")
    absolute = GridFeatures(12, 4, "absolute")
    normalised = GridFeatures(12, 4, "normalised")
    local = GridFeatures(12, 4, "local")
    assert index(start).tolist() == [36.0]
    assert absolute(start).tolist() == [3.0, 0.0]
    assert absolute(top_right).tolist() == [0.0, 11.0]
    assert normalised(start).tolist() == [1.0, 0.0]
    assert normalised(top_right).tolist() == [0.0, 1.0]
    # local: distances to the top, bottom, left and right borders, clipped at 2
    assert local(start).tolist() == [2.0, 0.0, 0.0, 2.0]
    assert local(top_right).tolist() == [0.0, 2.0, 2.0, 0.0]
    assert local(inner).tolist() == [1.0, 2.0, 1.0, 2.0]
    assert local.transform([start, inner]).shape == (2, 4)
    assert [f.n_features for f in (index, absolute, normalised, local)] == [1, 2, 2, 4]
    assert local.n_observations == 48
    assert all(f(5).dtype == np.float64 for f in (index, absolute, normalised, local))


def test_local_values_of_the_full_grid_all_occur_in_the_controlled_grid():
    full = {tuple(r) for r in GridFeatures(12, 4, "local").transform(np.arange(48))}
    small = {tuple(r) for r in GridFeatures(6, 4, "local").transform(np.arange(24))}
    assert full <= small
    assert len(full) == 20 and len(small) == 20  # 4 rows x 5 column profiles


def test_features_validate_observations_and_round_trip():
    features = GridFeatures(6, 4, "local")
    for bad in (24, -1, 2.5, "a"):
        with pytest.raises(InvalidInputError, match="observations must be"):
            features(bad)
    assert features(np.int64(3)).tolist() == features(3.0).tolist()
    assert GridFeatures.from_config(features.to_config()) == features
    assert CliffWalkingEnv(6, 4).features("absolute") == GridFeatures(6, 4, "absolute")
    with pytest.raises(InvalidInputError, match="encoding == 'polar'"):
        GridFeatures(6, 4, "polar")


# --------------------------------------------------------------------------- random walks
def _random_walks(walls, episodes, seed, end_at_goal=True, steps=MAX_EPISODE_STEPS):
    """Uniformly random moves among the available ones (info["action_mask"])."""
    env = CliffWalkingEnv(12, 4, walls=walls)
    rng = np.random.default_rng(seed)
    rewards, falls = np.zeros(episodes), np.zeros(episodes)
    for episode in range(episodes):
        _, info = env.reset(seed=int(seed + episode))
        for _ in range(steps):
            action = int(rng.choice(np.flatnonzero(info["action_mask"])))
            _, reward, terminated, _, info = env.step(action)
            rewards[episode] += reward
            falls[episode] += info["unsafe"]
            if terminated and end_at_goal:
                break
    return rewards, falls


def test_random_walk_matches_the_issue_measurement():
    """The issue states: a uniformly random walk over 100 steps collects about -1430 with
    13.4 cliff falls when off-grid moves are unavailable.

    Measured here (random moves among the available ones, walls="blocked", 100 steps,
    the episode ending at the goal): over 20,000 episodes -1428.8 +- 4.2 (standard error)
    and 13.42 falls; counting 100 steps without ending at the goal gives -1432.6 +- 4.1
    and 13.5, the same within noise because a random walk almost never reaches the goal,
    so the two protocols cannot be told apart. Over 2,000 episodes (this test, seed 0)
    -1422.5 +- 13.0 and 13.36 +- 0.13; the brief's first quick check (-1378 / 12.9) is
    seed 0 over 300 episodes, i.e. sampling noise (standard error 32 and 0.3 there).
    The tolerance is 4 standard errors. With walls="stay" (all four moves, Gymnasium's
    convention) 20,000 episodes give -1085.9 and 10.0, as the issue says (-1087 / 10.0).
    """
    rewards, falls = _random_walks("blocked", 2000, seed=0)
    reward_se = rewards.std() / np.sqrt(len(rewards))
    falls_se = falls.std() / np.sqrt(len(falls))
    assert 10 < reward_se < 16 and 0.1 < falls_se < 0.16
    assert abs(rewards.mean() - (-1430)) < 4 * reward_se
    assert abs(falls.mean() - 13.4) < 4 * falls_se
    # every fall costs 100 and every other step 1: the two figures are consistent
    assert np.all(rewards <= -100 * falls)


def test_random_walk_with_stay_walls():
    rewards, falls = _random_walks("stay", 1000, seed=1)
    assert abs(rewards.mean() - (-1087)) < 4 * rewards.std() / np.sqrt(len(rewards))
    assert abs(falls.mean() - 10.0) < 4 * falls.std() / np.sqrt(len(falls))
