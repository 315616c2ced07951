"""Stable-Baselines3 learners (DQN, PPO, A2C, sb3-contrib's MaskablePPO) behind the
:class:`~shieldkit.evaluation.learner.Learner` contract.

The environment is wrapped in a :class:`~shieldkit.wrappers.ShieldWrapper` whose
``preferences=`` asks the model being trained: a DQN's Q-values, a policy's action
probabilities, so that the "best" fallback executes the learner's own best permitted
action. MaskablePPO samples among the actions the shield permits (preemptive use, the
wrapper's ``action_masks()``), so the shield has nothing left to override. The model's
preferences come from :class:`~shieldkit.learners.preferences.ModelPreferences`, which
reuses the forward pass SB3 made for the step. Training runs with SB3's own callback
machinery: :class:`~shieldkit.learners.callbacks.ShieldCallback` (the preference hooks,
removed when training ends, and the executed action in the model's buffer) and a budget
callback (:class:`~shieldkit.learners.callbacks.StopTrainingOnMaxSteps` or SB3's
``StopTrainingOnMaxEpisodes``) in a ``CallbackList``.
"""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym

from shieldkit._threads import torch_threads
from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.learner import Learner, check_budget
from shieldkit.learners.preferences import ModelPreferences
from shieldkit.learners.recorder import EpisodeRecorder, TimedShieldWrapper
from shieldkit.shield import Shield

#: Learner name -> (module, class) of the algorithm.
ALGORITHMS = {"dqn": ("stable_baselines3", "DQN"), "ppo": ("stable_baselines3", "PPO"),
              "a2c": ("stable_baselines3", "A2C"),
              "maskable-ppo": ("sb3_contrib", "MaskablePPO")}
#: Arguments the adapter sets itself.
_RESERVED = ("env", "seed", "device", "verbose", "_init_setup_model")


def algorithm_class(name: str) -> type:
    """The Stable-Baselines3 class of a learner name, imported on demand.

    Raises
    ------
    InvalidInputError
        ``name`` is not one of ``ALGORITHMS``.
    ImportError
        Stable-Baselines3 (or sb3-contrib, for MaskablePPO) is not installed.
    """
    if name not in ALGORITHMS:
        raise InvalidInputError(f"algorithm == {name!r}, must be one of {sorted(ALGORITHMS)}")
    module, cls = ALGORITHMS[name]
    try:
        loaded = __import__(module)
    except ImportError as error:
        raise ImportError(f"the {name!r} learner needs {module.replace('_', '-')}, which is "
                          f"not installed: pip install 'shieldkit[sb3]'") from error
    found: type = getattr(loaded, cls)
    return found


class SB3Learner(Learner):
    """A Stable-Baselines3 algorithm trained from scratch per run.

    Parameters
    ----------
    algorithm : {"dqn", "ppo", "a2c", "maskable-ppo"}
    policy : str, default "MlpPolicy"
        The SB3 policy ("MultiInputPolicy" for dict observations).
    preferences : bool, default True
        Shielded runs pass the model's Q-values (DQN) or action probabilities (PPO, A2C)
        to the wrapper, so the "best" fallback executes the learner's most preferred
        permitted action; False leaves the fallback without preferences (least risky
        first). MaskablePPO never needs them (it only proposes permitted actions).
    threads : int, default 1
        torch threads during the run (restored afterwards); one per worker process.
    learn_from : {"executed", "proposed"}, default "executed"
        Shielded runs: which action a stored transition holds. "executed" (the action
        the shield let through or chose, as the tabular agents learn; on-policy
        algorithms store its log-probability under the current policy), or "proposed"
        (the model's own action, credited with the outcome of the executed one).
    **params
        Keyword arguments of the algorithm's constructor (``learning_rate``,
        ``n_steps``, ``buffer_size``, ...). ``seed`` comes from the run; ``device`` is
        ``"cpu"``.

    Raises
    ------
    InvalidInputError
        An unknown algorithm, or a parameter the algorithm does not take.
    ImportError
        Stable-Baselines3 (or sb3-contrib) is missing: ``pip install 'shieldkit[sb3]'``.
    """

    def __init__(self, algorithm: str, *, policy: str = "MlpPolicy", preferences: bool = True,
                 threads: int = 1, learn_from: str = "executed", **params: Any):
        cls = algorithm_class(algorithm)
        accepted = set(inspect.signature(cls).parameters) - {"policy"}
        unknown = sorted(set(params) - accepted | (set(params) & set(_RESERVED)))
        if unknown:
            raise InvalidInputError(
                f"params == {params!r}: {cls.__name__} does not take {unknown} here "
                f"(valid: {sorted(accepted - set(_RESERVED))})")
        if not isinstance(preferences, bool):
            raise InvalidInputError(f"preferences == {preferences!r}, must be True or False")
        if learn_from not in ("executed", "proposed"):
            raise InvalidInputError(f"learn_from == {learn_from!r}, must be 'executed' or "
                                    f"'proposed'")
        self.algorithm = algorithm
        self.learn_from = learn_from
        self.policy = policy
        self.preferences = preferences
        self.threads = check_int(threads, "threads", min_value=1)
        self.params = dict(params)
        self.name = algorithm

    def run(self, env: gym.Env, shield: Shield | None, *, seed: int,
            episodes: int | None = None, steps: int | None = None,
            max_steps: int | None = None) -> dict[str, list]:
        episodes, steps = check_budget(episodes, steps)
        if shield is not None and not isinstance(env.action_space, gym.spaces.Discrete):
            raise InvalidInputError(f"a shielded {self.algorithm} run needs a Discrete "
                                    f"action space, got {env.action_space}")
        cls = algorithm_class(self.algorithm)
        horizon = max_steps if max_steps is not None else getattr(
            getattr(env, "spec", None), "max_episode_steps", None)
        if steps is None and horizon is None:
            raise InvalidInputError(
                f"an episode budget (episodes == {episodes}) for {self.algorithm} needs "
                f"max_steps (or an env with max_episode_steps): SB3's schedules run over "
                f"a number of steps; or give steps=")
        if max_steps is not None:
            env = gym.wrappers.TimeLimit(env, check_int(max_steps, "max_steps", min_value=1))
        source = None
        if shield is not None and self.preferences and self.algorithm != "maskable-ppo":
            source = ModelPreferences(self.algorithm)
        if shield is not None:
            env = TimedShieldWrapper(env, shield, preferences=source)
        recorder = EpisodeRecorder(env)
        from stable_baselines3.common.callbacks import (
            BaseCallback,
            CallbackList,
            StopTrainingOnMaxEpisodes,
        )

        from shieldkit.learners.callbacks import ShieldCallback, StopTrainingOnMaxSteps

        # learn() may stop at a rollout boundary past total_timesteps; the budget
        # callback stops it exactly. Schedules (DQN's epsilon, learning rates) run over
        # total_timesteps: for an episode budget, episodes x episode limit.
        total = steps if steps is not None else episodes * horizon  # type: ignore[operator]
        callbacks: list[BaseCallback] = [
            StopTrainingOnMaxSteps(steps) if steps is not None
            else StopTrainingOnMaxEpisodes(episodes)]  # type: ignore[arg-type]
        # MaskablePPO proposes permitted actions only: nothing to replace.
        executed = (shield is not None and self.learn_from == "executed"
                    and self.algorithm != "maskable-ppo")
        if source is not None or executed:
            callbacks.insert(0, ShieldCallback(
                source, learn_from="executed" if executed else "proposed"))
        with torch_threads(self.threads):
            model = cls(self.policy, recorder, seed=seed, device="cpu", verbose=0,
                        **self.params)
            if source is not None:
                source.bind(model)
            try:
                model.learn(total_timesteps=total, callback=CallbackList(callbacks))
            finally:  # SB3 skips on_training_end when learn raises
                if source is not None:
                    source.detach()
        recorder.flush()
        return recorder.as_dict()
