"""Per-episode metrics of a learner that owns its own loop (Stable-Baselines3's).

:class:`TimedShieldWrapper` is a :class:`~shieldkit.wrappers.ShieldWrapper` that also
times its gate; :class:`EpisodeRecorder`, the outermost wrapper of the environment a
learner trains on, turns every step's ``info`` into the metrics of
``shieldkit.evaluation.episodes.METRICS``, exactly as the tabular episode loop
counts them.
"""

from __future__ import annotations

import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from shieldkit.decision import Decision
from shieldkit.evaluation.episodes import METRICS, EpisodeLog
from shieldkit.shield import Shield
from shieldkit.wrappers import PreferenceSource, ShieldWrapper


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
    log : EpisodeLog
        One entry per finished episode (and, after :meth:`flush`, the unfinished one).
    total_steps : int
        Environment steps so far.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.log = EpisodeLog()
        self.total_steps = 0
        self._gate = env if isinstance(env, TimedShieldWrapper) else None
        self._open = False
        self._env_mask: np.ndarray | None = None
        self._start_episode()

    def _start_episode(self) -> None:
        self._reward, self._unsafe, self._overrides, self._no_safe = 0.0, 0, 0, 0
        self._steps = 0
        gate = self._gate
        self._gate_start = (gate.gate_ns, gate.gates) if gate is not None else (0, 0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        if self._open and self._steps:
            self._close(goal=0)  # a reset in mid-episode ends it, truncated
        obs, info = self.env.reset(seed=seed, options=options)
        self._env_mask = _mask(info)
        self._start_episode()
        self._open = True
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.total_steps += 1
        self._steps += 1
        self._reward += float(reward)
        flag = info.get("unsafe")
        self._unsafe += bool(info.get("cost", 0.0) > 0) if flag is None else bool(flag)
        decision = info.get("shield")
        if decision is not None:
            self._overrides += bool(decision["intervened"])
            self._no_safe += bool(decision["no_safe_action"])
        self._env_mask = _mask(info)
        if terminated:
            self._close(goal=int(bool(info.get("goal", True))))
        elif truncated:
            self._close(goal=0)
        return obs, reward, terminated, truncated, info

    def _close(self, goal: int) -> None:
        log, gate = self.log, self._gate
        log.reward.append(self._reward)
        log.unsafe.append(self._unsafe)
        log.overrides.append(self._overrides)
        log.no_safe_action.append(self._no_safe)
        log.goal.append(goal)
        log.steps.append(self._steps)
        gates = gate.gates - self._gate_start[1] if gate is not None else 0
        log.gate_us.append((gate.gate_ns - self._gate_start[0]) / gates / 1e3
                           if gate is not None and gates else 0.0)
        self._open = False
        self._start_episode()

    def flush(self) -> None:
        """Record the unfinished episode (cut by the end of training), if it has steps."""
        if self._open and self._steps:
            self._close(goal=0)

    @property
    def episodes(self) -> int:
        """Finished episodes so far."""
        return len(self.log.steps)

    def as_dict(self) -> dict[str, list]:
        """The metrics so far, one list per name of ``METRICS``."""
        return {name: list(getattr(self.log, name)) for name in METRICS}

    def action_masks(self) -> np.ndarray:
        """For maskable learners: the shield's mask when shielded, else the actions the
        environment reports available (``info["action_mask"]``), else every action."""
        if self._gate is not None:
            return self._gate.action_masks()
        if self._env_mask is not None:
            return self._env_mask.copy()
        return np.ones(int(self.action_space.n), dtype=bool)  # type: ignore[attr-defined]


def _mask(info: dict[str, Any]) -> np.ndarray | None:
    mask = info.get("action_mask")
    return None if mask is None else np.asarray(mask, dtype=bool)
