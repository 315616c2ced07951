"""A Gymnasium wrapper that puts a shield between an agent and a discrete-action env.

:class:`ShieldWrapper` gates every ``step`` (post-posed use: the executed action replaces
a blocked proposal) and exposes ``action_masks()`` for learners that choose among
permitted actions beforehand (preemptive use, sb3-contrib's ``MaskablePPO`` convention).
Each step reports the decision in ``info["shield"]`` and a safety cost in
``info["cost"]`` (Safety-Gymnasium's convention: 1.0 for an unsafe step, else 0.0).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.info import (
    COST,
    EXECUTED,
    INTERVENED,
    NO_SAFE_ACTION,
    PROPOSED,
    RISK,
    SHIELD,
    UNSAFE,
    action_mask_of,
    safety_info,
)
from shieldkit.shield import Shield
from shieldkit.shield.decision import Decision
from shieldkit.wrappers._common import (
    PreferenceSource,
    UnsafePredicate,
    check_callable,
    check_shield,
)


# reward: what the env returned (Gymnasium types it SupportsFloat), passed on unconverted.
def step_cost(info: dict[str, Any], unsafe: UnsafePredicate | None, obs: Any, action: int,
              next_obs: Any, reward: Any) -> None:
    """Add ``info["cost"]`` (and ``info["unsafe"]``) to one step's info unless the
    environment reports a cost: from ``info["unsafe"]``, else the predicate, else 0."""
    if COST in info:
        return
    if UNSAFE in info:
        info[COST] = 1.0 if info[UNSAFE] else 0.0
    elif unsafe is not None:
        info.update(safety_info(bool(unsafe(obs, action, next_obs, reward))))
    else:
        info[COST] = 0.0


def _is_index(action: Any, n: int) -> bool:
    """Whether ``action`` is an int (or numpy integer) in ``[0, n)``."""
    return bool((action.__class__ is int or isinstance(action, np.integer)) and 0 <= action < n)


class ShieldWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Applies a :class:`~shieldkit.Shield` to every step of a discrete-action environment.

    ``step(action)`` asks the shield about ``action`` in the current observation and
    executes the shield's action instead when it overrides. The wrapper holds the last
    observation itself (a ``gymnasium.ActionWrapper`` could not: the shield needs it).

    Parameters
    ----------
    env : gymnasium.Env
        Discrete action space ``Discrete(n)`` with ``n == shield.n_actions``.
    shield : Shield
        Its feature map turns the environment's observations into predictor states. With
        a finite observation space every decision is precomputed and a step costs a
        dictionary lookup more than the bare step.
    unsafe : callable ``(state, action, next_state, reward) -> bool``, optional
        Labels a transition unsafe, for environments whose ``info`` has neither
        ``"cost"`` nor ``"unsafe"`` (for example
        :func:`~shieldkit.envs.transition_table.cliff_fall` for ``CliffWalking-v1``).
    preferences : callable ``observation -> array (n_actions,)``, optional
        The learner's preference per action (a DQN's Q-values, a policy's action
        probabilities): the "best" fallback then executes the learner's most preferred
        permitted action instead of the least risky one. It is called only when the
        proposal is blocked and the fallback reads preferences (a learner's forward pass
        costs more than the gate); the decisions are those of always passing them.

    Notes
    -----
    Every ``step`` adds to ``info``:

    - ``info["shield"]``: a dict with ``proposed`` (int), ``executed`` (int), ``risk``
      (array (n_actions,), the predicted P(unsafe) of every action in the observation
      the decision was made in), ``intervened`` (bool, ``executed != proposed``) and
      ``no_safe_action`` (bool: nothing was permitted; the shield's
      ``when_none_permitted`` rule chose the executed action), and what a stateful
      shield's episode state is after the step (:meth:`Shield.memory_info
      <shieldkit.shield.Shield.memory_info>`: a risk budget's ``budget``, a
      specification's ``automaton_state``).
    - ``info["cost"]``: kept when the environment reports it; otherwise ``1.0`` if the
      step was unsafe (from ``info["unsafe"]`` if present, else the ``unsafe``
      predicate), else ``0.0``. Without either source nothing marks a step unsafe and
      the cost is ``0.0``.

    When the environment reports ``info["action_mask"]`` (1 = available, Gymnasium's
    convention) on reset and step, unavailable actions are never permitted nor executed
    by the shield's fallback.

    Examples
    --------
    >>> import gymnasium as gym
    >>> from shieldkit import OraclePredictor, Shield
    >>> from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall
    >>> from shieldkit.wrappers import ShieldWrapper
    >>> env = gym.make("CliffWalking-v1")
    >>> shield = Shield(OraclePredictor(TransitionTableModel.from_env(env, cliff_fall)))
    >>> env = ShieldWrapper(env, shield, unsafe=cliff_fall)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(1)  # right, into the cliff
    >>> info["shield"]["proposed"], info["shield"]["executed"], info["cost"]
    (1, 0, 0.0)
    """

    def __init__(self, env: gym.Env, shield: Shield, *, unsafe: UnsafePredicate | None = None,
                 preferences: PreferenceSource | None = None):
        if not isinstance(env, gym.Env):
            raise InvalidInputError(f"Expected env to be a `gymnasium.Env` but got {type(env)}")
        # Recorded so that env.spec can rebuild the wrapper (it shares this shield).
        gym.utils.RecordConstructorArgs.__init__(self, shield=shield, unsafe=unsafe,
                                                 preferences=preferences)
        gym.Wrapper.__init__(self, env)
        self.shield = check_shield(shield, env.action_space, "ShieldWrapper")
        self.unsafe = check_callable(unsafe, "unsafe",
                                     "(state, action, next_state, reward) -> bool")
        self.preferences = check_callable(preferences, "preferences",
                                          "observation -> array (n_actions,)")
        # Asked only when a proposal is blocked and the fallback reads preferences: a
        # learner's preferences (a forward pass of its network) cost far more than a gate.
        self._source = preferences if shield.fallback.uses_preferences else None
        # action_masks() scores a live shield's observation; the step that follows reuses
        # that scoring (one predictor call, and a failing predictor counted once).
        self._reuse_scores = not shield.is_precomputed
        self._scored: tuple[Any, np.ndarray, np.ndarray] | None = None
        self._n_actions = shield.n_actions
        self._obs: Any = None
        self._env_mask: np.ndarray | None = None
        self._needs_reset = True
        self._last_decision: Decision | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.shield.start_episode(obs)
        self._obs = obs
        self._env_mask = action_mask_of(info, self._n_actions)
        self._needs_reset = False
        self._last_decision = None
        self._scored = None
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call ShieldWrapper.step before reset()")
        obs = self._obs
        # No action_space.contains here: the shield checks the action (a precomputed
        # shield with a dict lookup), which keeps the step close to the bare one.
        decision = self._gate(obs, action)
        self._scored = None
        executed = decision.action
        next_obs, reward, terminated, truncated, info = self.env.step(executed)
        self.shield.observe(obs, executed, next_obs, info=info)
        info[SHIELD] = {PROPOSED: decision.proposed, EXECUTED: executed, RISK: decision.risk,
                        INTERVENED: decision.overridden,
                        NO_SAFE_ACTION: decision.no_safe_action, **self.shield.memory_info()}
        step_cost(info, self.unsafe, obs, executed, next_obs, reward)
        self._obs = next_obs
        self._env_mask = action_mask_of(info, self._n_actions)
        self._last_decision = decision
        return next_obs, reward, terminated, truncated, info

    def _gate(self, obs: Any, action: Any) -> Decision:
        """The shield's decision on ``action`` in ``obs``, reusing the scoring of
        ``action_masks()`` when there was one. The learner's preferences are asked for
        only when the proposal is blocked (the decision is the same as with them always
        given: a permitted proposal never reads them)."""
        shield, source, mask, scored = self.shield, self._source, self._env_mask, self._scored
        scores = scored[1:] if scored is not None and scored[0] is obs else None
        if source is None or not _is_index(action, self._n_actions):
            return shield.decide(obs, action, action_mask=mask, scores=scores,
                                 preferences=None if source is None else source(obs))
        risk_permitted = shield.score(obs) if scores is None else scores
        permitted = risk_permitted[1]
        passes = bool(permitted[action]) and (mask is None or bool(mask[action]))
        return shield.decide(obs, action, preferences=None if passes else source(obs),
                             action_mask=mask,
                             scores=None if shield.is_precomputed else risk_permitted)

    def action_masks(self) -> np.ndarray:
        """Boolean array (n_actions,): the actions the shield permits in the current
        observation (and the environment makes available); a new array on every call.

        When the shield permits nothing, the mask holds what the shield would execute
        then (:meth:`Shield.none_permitted_mask`: the least risky available action(s) by
        default, or the action declared by ``when_none_permitted``), so that a maskable
        learner always has an action to choose.
        """
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call ShieldWrapper.action_masks before reset()")
        obs = self._obs
        if self._reuse_scores:
            risk, permitted = self.shield.score(obs)
            self._scored = (obs, risk, permitted.copy())
        else:
            permitted = self.shield.action_mask(obs)
            risk = None
        available = self._env_mask
        if available is not None:
            permitted &= available
        if not permitted.any():
            if available is None:
                available = np.ones(self.shield.n_actions, dtype=bool)
            permitted = self.shield.none_permitted_mask(
                obs, self.shield.risk(obs) if risk is None else risk, available)
        return permitted

    @property
    def last_decision(self) -> Decision | None:
        """The shield's decision of the last step (None after reset)."""
        return self._last_decision
