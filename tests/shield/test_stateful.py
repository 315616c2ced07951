"""The stateful-shield contract: one memory per sub-environment, started at every reset
and advanced after every executed step, by every caller, with no special case.

The shield under test is a toy :class:`StatefulShield` written here against the public
hooks only: an exact Cliff Walking shield that, in addition, allows at most ``LIMIT``
consecutive executions of "right" (action 1) per episode. Its memory is the length of
the current run of "right"s, so whether a caller started and advanced it correctly
shows in the executed actions.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from shieldkit import OraclePredictor, Shield
from shieldkit.envs import TransitionTableModel, cliff_fall
from shieldkit.errors import InvalidInputError
from shieldkit.shield import StatefulShield
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

LIMIT = 2
RIGHT = 1


class RunLimit(StatefulShield):
    """At most LIMIT consecutive "right"s, on top of an exact Cliff Walking shield."""

    def initial_memory(self, observation):
        return 0

    def next_memory(self, memory, observation, action, next_observation, info):
        return memory + 1 if action == RIGHT else 0

    def restrict(self, memory, observation, row):
        allowed = np.ones(self.n_actions, dtype=bool)
        allowed[RIGHT] = memory < LIMIT
        return allowed

    def memory_info(self, *, env=0):
        return {"run": self._memories.get(env)}


def model():
    return TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)


def run_limit(**kwargs):
    return RunLimit(OraclePredictor(model()), **kwargs)


def longest_run(actions):
    best = run = 0
    for a in actions:
        run = run + 1 if a == RIGHT else 0
        best = max(best, run)
    return best


def test_the_memory_restricts_and_only_restricts():
    shield, base = run_limit(), Shield(OraclePredictor(model()))
    shield.start_episode(36)
    for cell in range(48):  # an empty run allows everything the base shield permits
        np.testing.assert_array_equal(shield.action_mask(cell), base.action_mask(cell))
    for s in (24, 25):
        shield.observe(s, RIGHT, s + 1)
    for cell in range(48):  # a full run removes "right", and only "right"
        expected = base.action_mask(cell)
        expected[RIGHT] = False
        np.testing.assert_array_equal(shield.action_mask(cell), expected)
    shield.start_episode(36)
    executed = []
    s = 24  # row 2: "right" is safe along the row
    for _ in range(6):
        decision = shield.decide(s, RIGHT)
        executed.append(decision.action)
        shield.observe(s, decision.action, s + 1 if decision.action == RIGHT else s)
        s = s + 1 if decision.action == RIGHT else s
    assert executed == [1, 1, 0, 1, 1, 0]  # the third "right" of a run is replaced
    assert shield.stats.overrides == 2


def test_the_contract_is_enforced():
    shield = run_limit()
    with pytest.raises(InvalidInputError, match=r"env == 0 has no episode.*start_episode"):
        shield.decide(36, 0)
    with pytest.raises(InvalidInputError, match=r"env == 3 has no episode"):
        shield.action_mask(36, env=3)
    shield.start_episode(36)
    shield.decide(36, 0)
    with pytest.raises(InvalidInputError, match=r"observe\(observation, executed action"):
        shield.decide(24, 0)
    shield.observe(36, 0, 24)
    shield.decide(24, 0)
    shield.start_episode(36)  # a reset forgets the unobserved decision
    shield.decide(36, 0)


def test_a_copy_has_its_own_episodes():
    shield = run_limit()
    shield.start_episode(24)
    for s in (24, 25):
        shield.observe(s, RIGHT, s + 1)
    for clone in (copy.copy(shield), copy.deepcopy(shield)):
        assert clone.memory() == LIMIT
        clone.start_episode(24)
        assert clone.memory() == 0 and shield.memory() == LIMIT


def test_shield_wrapper_drives_the_contract():
    env = ShieldWrapper(gym.make("CliffWalking-v1", max_episode_steps=15), run_limit(),
                        unsafe=cliff_fall)
    executed: list[list[int]] = [[]]
    env.reset(seed=0)
    for _ in range(120):
        *_, terminated, truncated, info = env.step(RIGHT)
        executed[-1].append(info["shield"]["executed"])
        run = 0
        for a in executed[-1]:
            run = run + 1 if a == RIGHT else 0
        assert info["shield"]["run"] == run  # the memory after the step, in info
        if terminated or truncated:
            env.reset()
            executed.append([])
    assert len(executed) > 3
    for episode in executed:
        assert longest_run(episode) <= LIMIT
    assert max(longest_run(e) for e in executed) == LIMIT


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_wrapper_keeps_one_memory_per_sub_environment(mode):
    """Three sub-environments, each proposing "right" with its own probability; each
    one's executed runs respect the limit within its own episodes, which restart the
    memory (the autoreset modes deliver the new episode differently)."""
    n = 3
    vector = gym.make_vec("CliffWalking-v1", num_envs=n, vectorization_mode="sync",
                          vector_kwargs={"autoreset_mode": mode},
                          wrappers=[lambda e: gym.wrappers.TimeLimit(e, 12)])
    shield = run_limit()
    wrapped = VectorShieldWrapper(vector, shield, unsafe=cliff_fall)
    wrapped.reset(seed=1)
    rng = np.random.default_rng(5)
    runs = [[[]] for _ in range(n)]
    longest = 0
    for _ in range(150):
        proposals = np.where(rng.random(n) < [1.0, 0.8, 0.5], RIGHT, 0)
        *_, terminated, truncated, info = wrapped.step(proposals)
        for i in range(n):
            if not info["shield"]["autoreset"][i]:
                runs[i][-1].append(int(info["shield"]["executed"][i]))
            if terminated[i] or truncated[i]:
                runs[i].append([])
    for i in range(n):
        assert len(runs[i]) > 2, i
        for episode in runs[i]:
            assert longest_run(episode) <= LIMIT, (i, episode)
            longest = max(longest, longest_run(episode))
    assert longest == LIMIT
    wrapped.close()


def test_decide_batch_decides_each_row_in_its_own_memory():
    batch, singles = run_limit(), [run_limit() for _ in range(3)]
    cells = [24, 25, 26]
    for i, cell in enumerate(cells):
        batch.start_episode(cell, env=i)
        singles[i].start_episode(cell)
    for run in range(4):
        for i, cell in enumerate(cells[: run % 3 + 1]):  # a different run length per row
            batch.observe(cell, RIGHT, cell, env=i)
            singles[i].observe(cell, RIGHT, cell)
    decided = batch.decide_batch(cells, [RIGHT, RIGHT, RIGHT])
    for i, cell in enumerate(cells):
        alone = singles[i].decide(cell, RIGHT)
        assert decided.action[i] == alone.action, i
        np.testing.assert_array_equal(decided.permitted[i], alone.permitted)
    assert batch.stats.as_dict() == {
        key: sum(s.stats.as_dict()[key] for s in singles) for key in batch.stats.as_dict()}
    with pytest.raises(InvalidInputError, match="envs has shape"):
        batch.decide_batch(cells, [0, 0, 0], envs=[0, 1])
