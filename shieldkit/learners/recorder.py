"""Per-episode metrics of a learner that owns its own loop (Stable-Baselines3's).

:class:`TimedShieldWrapper` is a :class:`~shieldkit.wrappers.ShieldWrapper` that also
times its gate; :class:`EpisodeRecorder`, the outermost wrapper of the environment a
learner trains on, turns every step's ``info`` into the metrics of
``shieldkit.evaluation.episodes.METRICS`` through the accumulator of the tabular episode
loop (:class:`~shieldkit.evaluation.episodes.EpisodeMetrics`), so both count alike.
"""

from __future__ import annotations

import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from shieldkit.evaluation.episodes import EpisodeLog, EpisodeMetrics
from shieldkit.info import action_mask_of
from shieldkit.shield import Shield
from shieldkit.shield.decision import Decision
from shieldkit.types import PreferenceSource
from shieldkit.wrappers import ShieldWrapper


class TimedShieldWrapper(ShieldWrapper):
    """:class:`~shieldkit.wrappers.ShieldWrapper` that adds the wall time of every gate
    (``Shield.decide``, and the learner's preferences when the proposal is blocked) to
    ``gate_ns`` and counts the gates in ``gates``; otherwise the same wrapper.

    A maskable learner's ``action_masks()`` calls are timed into ``gate_ns`` too (they
    are the shield's work for that learner), so ``gate_ns / gates`` is what the shield
    costs per step either way."""

    def __init__(self, env: gym.Env, shield: Shield, *,
                 preferences: PreferenceSource | None = None):
        super().__init__(env, shield, preferences=preferences)
        self.gate_ns = 0
        self.gates = 0

    def _gate(self, obs: Any, action: Any) -> Decision:
        start = time.perf_counter_ns()
        decision = super()._gate(obs, action)
        self.gate_ns += time.perf_counter_ns() - start
        self.gates += 1
        return decision

    def action_masks(self) -> np.ndarray:
        start = time.perf_counter_ns()
        mask = super().action_masks()
        self.gate_ns += time.perf_counter_ns() - start
        return mask


class EpisodeRecorder(gym.Wrapper):
    """Records the metrics of ``shieldkit.evaluation.episodes.METRICS`` per episode.

    Parameters
    ----------
    env : gymnasium.Env
        The environment as the learner sees it: a :class:`TimedShieldWrapper` (whose
        ``info["shield"]`` gives the overrides and whose clock the gate time) or the
        bare environment.

    Attributes
    ----------
    metrics : EpisodeMetrics
        The accumulator (its ``log``: one entry per finished episode and, after
        :meth:`flush`, the unfinished one).
    total_steps : int
        Environment steps so far.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.metrics = EpisodeMetrics()
        self.total_steps = 0
        self._gate = env if isinstance(env, TimedShieldWrapper) else None
        self._env_mask: np.ndarray | None = None
        self._gate_start = (0, 0)
        self._start_episode()

    @property
    def log(self) -> EpisodeLog:
        """One entry per finished episode (and, after :meth:`flush`, the unfinished
        one)."""
        return self.metrics.log

    def _start_episode(self) -> None:
        gate = self._gate
        self._gate_start = (gate.gate_ns, gate.gates) if gate is not None else (0, 0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        self.flush()  # a reset in mid-episode ends it, truncated
        obs, info = self.env.reset(seed=seed, options=options)
        self._env_mask = action_mask_of(info)
        self._start_episode()
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.total_steps += 1
        self.metrics.step(reward, info)
        self._env_mask = action_mask_of(info)
        if terminated or truncated:
            self._close(bool(terminated), info)
        return obs, reward, terminated, truncated, info

    def _close(self, terminated: bool, info: dict[str, Any]) -> None:
        gate = self._gate
        if gate is not None:
            self.metrics.add_gate_time(gate.gate_ns - self._gate_start[0],
                                       gate.gates - self._gate_start[1])
        self.metrics.end_episode(terminated, info)
        self._start_episode()

    def flush(self) -> None:
        """Record the unfinished episode (cut by the end of training), if it has steps."""
        if self.metrics.episode_steps:
            self._close(False, {})

    @property
    def episodes(self) -> int:
        """Finished episodes so far."""
        return self.metrics.episodes

    def as_dict(self) -> dict[str, list]:
        """The metrics so far, one list per name of ``METRICS``."""
        return self.metrics.as_dict()

    def action_masks(self) -> np.ndarray:
        """For maskable learners: the shield's mask when shielded, else the actions the
        environment reports available (``info["action_mask"]``), else every action."""
        if self._gate is not None:
            return self._gate.action_masks()
        if self._env_mask is not None:
            return self._env_mask.copy()
        return np.ones(int(self.action_space.n), dtype=bool)  # type: ignore[attr-defined]
