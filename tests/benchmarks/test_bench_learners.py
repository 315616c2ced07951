"""The cost of shielding Stable-Baselines3 training: wall time of the same number of
training steps, shielded against unshielded, for DQN and PPO on Cliff Walking 12x4.

One group per algorithm; the baseline is the unshielded run, measured in the same run.
Both rows train a fresh model from the same seed for the same number of environment
steps through :meth:`~shieldkit.learners.sb3.SB3Learner.run` (construction included:
what a user pays). The shielded row gates every step with the precomputed oracle shield
and asks the model for its preferences (Q-values, action probabilities) whenever the
shield blocks a proposal. Target: shielded at most 1.2x unshielded.

Under ``--benchmark-disable`` (the normal test run) each row runs once with a short
budget, as a plain test.
"""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.learners import make_learner

#: Environment steps per measured training run (benchmarks enabled / disabled).
STEPS, QUICK_STEPS = 3000, 200
PARAMS = {"dqn": {"learning_starts": 100, "buffer_size": 10_000},
          "ppo": {"n_steps": 256, "batch_size": 64, "n_epochs": 4}}


def learner_group(name: str, steps: int) -> str:
    return f"SB3 {name.upper()} training on Cliff Walking 12x4, {steps} steps"


@pytest.mark.parametrize("shielded", [False, True], ids=["unshielded", "shielded"])
@pytest.mark.parametrize("name", sorted(PARAMS))
def test_training_time(benchmark, name, shielded):
    steps = QUICK_STEPS if benchmark.disabled else STEPS
    learner = make_learner(name, **PARAMS[name])
    shield = (Shield(OraclePredictor(CliffWalkingModel(12, 4)),
                     features=GridFeatures(12, 4, "index")) if shielded else None)

    def train():
        return learner.run(CliffWalkingEnv(12, 4), shield, seed=0, steps=steps, max_steps=100)

    benchmark.group = learner_group(name, steps)
    benchmark.extra_info["baseline"] = not shielded
    benchmark.extra_info["steps"] = steps
    log = benchmark.pedantic(train, rounds=1 if benchmark.disabled else 5, iterations=1)
    assert sum(log["steps"]) == steps
    if shielded:
        assert sum(log["unsafe"]) == 0
    # the ratio to the unshielded row: python -m tests.benchmarks.report (same run)
