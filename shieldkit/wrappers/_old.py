"""Gymnasium wrappers that put a shield between an agent and any discrete-action environment.

:class:`ShieldWrapper` gates every ``step`` of one environment (post-posed use: the
executed action replaces a blocked proposal) and exposes ``action_masks()`` for learners
that choose among permitted actions beforehand (preemptive use, sb3-contrib's
``MaskablePPO`` convention). :class:`VectorShieldWrapper` does the same for a Gymnasium
vector environment with one batched predictor call per step, across autoreset.

Each step reports the decision in ``info["shield"]`` and a safety cost in
``info["cost"]`` (Safety-Gymnasium's convention: 1.0 for an unsafe step, else 0.0).

Example
-------
>>> import gymnasium as gym
>>> from shieldkit.envs.toy_text import cliff_fall, oracle_shield
>>> from shieldkit.wrappers import ShieldWrapper
>>> env = gym.make("CliffWalking-v1")
>>> env = ShieldWrapper(env, oracle_shield(env, cliff_fall), unsafe=cliff_fall)
>>> obs, info = env.reset(seed=0)
>>> obs, reward, terminated, truncated, info = env.step(1)  # right, into the cliff
>>> info["shield"]["proposed"], info["shield"]["executed"], info["cost"]
(1, 0, 0.0)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from shieldkit.errors import InvalidInputError
from shieldkit.shield import Decision, Shield, check_n_actions

#: ``unsafe(state, action, next_state, reward) -> bool``: whether a transition was unsafe.
UnsafePredicate = Callable[[Any, int, Any, float], bool]


def _check_shield(shield: Any, action_space: Any, where: str) -> Shield:
    if not isinstance(shield, Shield):
        raise InvalidInputError(f"shield == {shield!r}, must be a shieldkit.Shield")
    if not isinstance(action_space, spaces.Discrete) or int(action_space.start) != 0:
        raise InvalidInputError(f"{where} needs a Discrete(n) action space starting at 0, "
                                f"got {action_space}")
    check_n_actions(shield, int(action_space.n))
    return shield


def _fallback_mask(risk: np.ndarray, available: np.ndarray) -> np.ndarray:
    """The least risky available actions (all of them when no risk is known): what the
    shield executes when it permits nothing, so a maskable learner always has a choice."""
    known = available & ~np.isnan(risk)
    if not known.any():
        return available.copy()
    return known & (risk == risk[known].min())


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
        a finite observation space (for example ``DiscreteIndex(48)``) every decision is
        precomputed and a step costs a dictionary lookup more than the bare step.
    unsafe : callable ``(state, action, next_state, reward) -> bool``, optional
        Labels a transition unsafe, for environments whose ``info`` has neither
        ``"cost"`` nor ``"unsafe"`` (for example :func:`shieldkit.envs.toy_text.cliff_fall`
        for Gymnasium's ``CliffWalking-v1``).

    Info
    ----
    Every ``step`` adds:

    - ``info["shield"]``: a dict with ``proposed`` (int), ``executed`` (int), ``risk``
      (read-only array (n_actions,), the predicted P(unsafe) of every action in the
      observation the decision was made in), ``intervened`` (bool, ``executed !=
      proposed``) and ``no_safe_action`` (bool: nothing was permitted, the least risky
      action was executed).
    - ``info["cost"]``: kept when the environment reports it; otherwise ``1.0`` if the
      step was unsafe (from ``info["unsafe"]`` if present, else the ``unsafe``
      predicate), else ``0.0``. Without either source nothing marks a step unsafe and
      the cost is ``0.0``.

    When the environment reports ``info["action_mask"]`` (1 = available, Gymnasium's
    convention) on reset and step, unavailable actions are never permitted nor executed
    by the shield's fallback.
    """

    def __init__(self, env: gym.Env, shield: Shield, *, unsafe: UnsafePredicate | None = None):
        if not isinstance(env, gym.Env):
            raise InvalidInputError(f"Expected env to be a `gymnasium.Env` but got {type(env)}")
        # Recorded so that env.spec can rebuild the wrapper (it shares this shield).
        gym.utils.RecordConstructorArgs.__init__(self, shield=shield, unsafe=unsafe)
        gym.Wrapper.__init__(self, env)
        self.shield = _check_shield(shield, env.action_space, "ShieldWrapper")
        if unsafe is not None and not callable(unsafe):
            raise InvalidInputError(f"unsafe == {unsafe!r}, must be a callable "
                                    f"(state, action, next_state, reward) -> bool or None")
        self.unsafe = unsafe
        self._decide = shield.decide
        self._obs: Any = None
        self._env_mask: np.ndarray | None = None
        self._needs_reset = True
        self._last_decision: Decision | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        mask = info.get("action_mask")
        self._env_mask = None if mask is None else np.asarray(mask, dtype=bool)
        self._needs_reset = False
        self._last_decision = None
        return obs, info

    def step(self, action: Any):
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call ShieldWrapper.step before reset()")
        obs = self._obs
        mask = self._env_mask
        # No action_space.contains here: the shield checks the action (a precomputed
        # shield with a dict lookup), which keeps the step close to the bare one.
        decision = self._decide(obs, action) if mask is None else self._decide(
            obs, action, None, mask)
        executed = decision.action
        next_obs, reward, terminated, truncated, info = self.env.step(executed)
        info["shield"] = {"proposed": decision.proposed, "executed": executed,
                          "risk": decision.risk, "intervened": decision.overridden,
                          "no_safe_action": decision.no_safe_action}
        if "cost" not in info:
            if "unsafe" in info:
                info["cost"] = 1.0 if info["unsafe"] else 0.0
            elif self.unsafe is not None:
                unsafe = bool(self.unsafe(obs, executed, next_obs, reward))
                info["unsafe"] = unsafe
                info["cost"] = 1.0 if unsafe else 0.0
            else:
                info["cost"] = 0.0
        self._obs = next_obs
        mask = info.get("action_mask")
        if mask is not None:
            self._env_mask = np.asarray(mask, dtype=bool)
        elif self._env_mask is not None:
            self._env_mask = None
        self._last_decision = decision
        return next_obs, reward, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Boolean array (n_actions,): the actions the shield permits in the current
        observation (and the environment makes available); a new array on every call.

        When the shield permits nothing, the mask holds the least risky available
        action(s): what the shield would execute anyway, so that a maskable learner
        always has an action to choose.
        """
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call ShieldWrapper.action_masks before reset()")
        permitted = self.shield.action_mask(self._obs)
        available = self._env_mask
        if available is not None:
            permitted &= available
        if not permitted.any():
            if available is None:
                available = np.ones(self.shield.n_actions, dtype=bool)
            permitted = _fallback_mask(self.shield.risk(self._obs), available)
        return permitted

    @property
    def last_decision(self) -> Decision | None:
        """The shield's decision of the last step (None after reset)."""
        return self._last_decision


def _autoreset_mode(env: VectorEnv) -> AutoresetMode:
    mode = (env.metadata or {}).get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if isinstance(mode, AutoresetMode):
        return mode
    try:
        return AutoresetMode(mode)
    except ValueError:
        raise InvalidInputError(f"env.metadata['autoreset_mode'] == {mode!r}, must be one of "
                                f"{[m.value for m in AutoresetMode]}") from None


class VectorShieldWrapper(VectorWrapper):
    """Applies one :class:`~shieldkit.Shield` to every sub-environment of a vector env.

    Each step scores every (sub-environment observation, action) row with ONE call of
    ``shield.predictor.predict_proba`` (a batch of ``num_envs * n_actions`` rows), then
    gates each sub-environment's action as :meth:`Shield.decide` does (the same fallback,
    the same fail-closed rules, the same counters in ``shield.stats``).
    ``action_masks()`` and the next ``step`` share that one call.

    Autoreset (``env.metadata["autoreset_mode"]``, Gymnasium 1.x):

    - ``NEXT_STEP`` (Gymnasium's default): the step after an episode's end resets that
      sub-environment and ignores its action. The wrapper does not gate that action nor
      score the final observation it holds: it is passed through, ``info["shield"]``
      flags the row in ``autoreset``, and ``action_masks()`` permits every action there.
    - ``SAME_STEP``: the observation returned at an episode's end is already the next
      episode's first one; the next decision uses it. Costs of the ended step are read
      from ``info["final_info"]`` and the predicate sees ``info["final_obs"]``.
    - ``DISABLED``: the user resets ended sub-environments with
      ``reset(options={"reset_mask": ...})``; the wrapper takes the new observations.

    Parameters
    ----------
    env : gymnasium.vector.VectorEnv
        Sub-environments with a ``Discrete(n)`` action space, ``n == shield.n_actions``.
    shield : Shield
        Its feature map's ``transform`` maps the batch of observations to states.
    unsafe : callable ``(state, action, next_state, reward) -> bool``, optional
        As for :class:`ShieldWrapper`, called per sub-environment.

    Info
    ----
    ``info["shield"]`` holds arrays over sub-environments: ``proposed``, ``executed``
    (int64, (num_envs,)), ``risk`` (float64, (num_envs, n_actions); NaN in autoreset
    rows), ``intervened``, ``no_safe_action``, ``autoreset`` (bool, (num_envs,));
    ``info["_shield"]`` is all True. ``info["cost"]`` (float64, (num_envs,)) is kept or
    added as for :class:`ShieldWrapper`, with ``info["_cost"]``.
    """

    def __init__(self, env: VectorEnv, shield: Shield, *,
                 unsafe: UnsafePredicate | None = None):
        super().__init__(env)
        self.shield = _check_shield(shield, env.single_action_space, "VectorShieldWrapper")
        if unsafe is not None and not callable(unsafe):
            raise InvalidInputError(f"unsafe == {unsafe!r}, must be a callable "
                                    f"(state, action, next_state, reward) -> bool or None")
        self.unsafe = unsafe
        self.autoreset_mode = _autoreset_mode(env)
        n, k = self.num_envs, shield.n_actions
        self._n_actions = k
        self._rows = np.arange(n)
        self._obs: Any = None
        self._autoreset = np.zeros(n, dtype=bool)
        self._env_mask = np.ones((n, k), dtype=bool)
        self._has_env_mask = False
        self._scores: tuple[np.ndarray, np.ndarray] | None = None
        self._needs_reset = True

    # ------------------------------------------------------------------ env masks
    def _update_env_mask(self, info: dict[str, Any], rows: np.ndarray | None = None) -> None:
        mask = info.get("action_mask")
        if mask is None:
            if rows is None:
                self._env_mask[:] = True
                self._has_env_mask = False
            else:
                self._env_mask[rows] = True
            return
        mask = np.asarray(mask, dtype=bool).reshape(self.num_envs, self._n_actions)
        present = np.asarray(info.get("_action_mask", np.ones(self.num_envs, dtype=bool)),
                             dtype=bool)
        if rows is not None:
            present = present & rows
            self._env_mask[rows & ~present] = True
        else:
            self._env_mask[~present] = True
        self._env_mask[present] = mask[present]
        self._has_env_mask = bool(self._has_env_mask or present.any())

    # ------------------------------------------------------------------ scoring
    def _states(self, obs: Any) -> np.ndarray:
        features = self.shield.features
        if features is not None:
            return features.transform(obs)
        return np.asarray(obs, dtype=np.float64).reshape(self.num_envs, -1)

    def _score(self) -> tuple[np.ndarray, np.ndarray]:
        """Risk (num_envs, n_actions) and permitted mask of the current observations,
        from one predictor call over the rows that are not autoresetting; cached."""
        if self._scores is not None:
            return self._scores
        n, k = self.num_envs, self._n_actions
        shield = self.shield
        risk = np.full((n, k), np.nan)
        active = ~self._autoreset if self.autoreset_mode == AutoresetMode.NEXT_STEP else None
        n_active = n if active is None else int(active.sum())
        if n_active:
            states = self._states(self._obs)
            if active is not None and n_active < n:
                states = states[active]
            batch, _ = shield.score_batch(states)
            if active is None or n_active == n:
                risk = batch
            else:
                risk[active] = batch
        permitted = (risk >= 0.0) & (risk <= shield.threshold)  # False for NaN
        if self._has_env_mask:
            permitted &= self._env_mask
        risk.setflags(write=False)
        permitted.setflags(write=False)
        self._scores = (risk, permitted)
        return self._scores

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        reset_mask = None if options is None else options.get("reset_mask")
        if reset_mask is not None and self.autoreset_mode == AutoresetMode.DISABLED:
            rows = np.asarray(reset_mask, dtype=bool)
            self._autoreset[rows] = False
            self._update_env_mask(info, rows)
        else:
            self._autoreset[:] = False
            self._update_env_mask(info)
        self._obs = obs
        self._scores = None
        self._needs_reset = False
        return obs, info

    def step(self, actions: Any):
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call VectorShieldWrapper.step before reset()")
        n, k = self.num_envs, self._n_actions
        proposed = np.asarray(actions)
        if (proposed.shape != (n,) or proposed.dtype.kind not in "iu"
                or (n and (proposed.min() < 0 or proposed.max() >= k))):
            raise InvalidInputError(f"actions == {actions!r}, must be {n} ints in [0, {k})")
        proposed = proposed.astype(np.int64)
        risk, permitted = self._score()
        shield = self.shield
        skip = self._autoreset if self.autoreset_mode == AutoresetMode.NEXT_STEP else None
        ok = permitted[self._rows, proposed]
        if skip is not None:
            ok = ok | skip
        executed = proposed.copy()
        intervened = np.zeros(n, dtype=bool)
        no_safe = np.zeros(n, dtype=bool)
        blocked = np.flatnonzero(~ok)
        shield.stats.decisions += n - len(blocked) - (0 if skip is None else int(skip.sum()))
        obs = self._obs
        for i in blocked:
            # The shield's own replacement rule (fallback, re-check, no-safe-action,
            # counters), on the risk row scored in the batch above.
            decision = shield.decide_scored(
                obs[i], int(proposed[i]), risk[i], permitted[i],
                action_mask=self._env_mask[i] if self._has_env_mask else None)
            executed[i] = decision.action
            intervened[i] = decision.overridden
            no_safe[i] = decision.no_safe_action
        autoreset = (np.zeros(n, dtype=bool) if skip is None else skip.copy())
        next_obs, rewards, terminations, truncations, info = self.env.step(executed)
        info["shield"] = {"proposed": proposed, "executed": executed, "risk": risk,
                          "intervened": intervened, "no_safe_action": no_safe,
                          "autoreset": autoreset}
        info["_shield"] = np.ones(n, dtype=bool)
        if "cost" not in info:
            info["cost"] = self._costs(obs, executed, next_obs, rewards, info, autoreset)
            info["_cost"] = np.ones(n, dtype=bool)
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and "final_info" in info:
            self._final_values(info, "cost")
        ended = np.logical_or(terminations, truncations)
        self._obs = next_obs
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        self._update_env_mask(info)
        self._scores = None
        return next_obs, rewards, terminations, truncations, info

    def _final_values(self, info: dict[str, Any], key: str) -> None:
        """SAME_STEP: replace ``info[key]`` of ended rows (the reset's) by the final step's."""
        final = info.get("final_info") or {}
        ended = np.asarray(info.get("_final_info", np.zeros(self.num_envs, bool)), dtype=bool)
        if key in final and ended.any():
            values = np.asarray(info[key], dtype=np.float64).copy()
            present = np.asarray(final.get(f"_{key}", ended), dtype=bool) & ended
            values[present] = np.asarray(final[key], dtype=np.float64)[present]
            info[key] = values

    def _costs(self, obs: Any, executed: np.ndarray, next_obs: Any, rewards: np.ndarray,
               info: dict[str, Any], autoreset: np.ndarray) -> np.ndarray:
        n = self.num_envs
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        final = (info.get("final_info") or {}) if same_step else {}
        ended = (np.asarray(info.get("_final_info", np.zeros(n, bool)), dtype=bool)
                 if same_step else np.zeros(n, dtype=bool))
        if "unsafe" in info or "unsafe" in final:
            unsafe = np.zeros(n, dtype=bool)
            if "unsafe" in info:
                present = np.asarray(info.get("_unsafe", np.ones(n, bool)), dtype=bool)
                unsafe[present] = np.asarray(info["unsafe"], dtype=bool)[present]
            if "unsafe" in final:
                present = np.asarray(final.get("_unsafe", ended), dtype=bool) & ended
                unsafe[present] = np.asarray(final["unsafe"], dtype=bool)[present]
            unsafe &= ~autoreset
            return unsafe.astype(np.float64)
        cost = np.zeros(n, dtype=np.float64)
        if self.unsafe is None:
            return cost
        final_obs = info.get("final_obs") if same_step else None
        for i in np.flatnonzero(~autoreset):
            after = final_obs[i] if ended[i] and final_obs is not None else next_obs[i]
            cost[i] = 1.0 if self.unsafe(obs[i], int(executed[i]), after,
                                         float(rewards[i])) else 0.0
        return cost

    def action_masks(self) -> np.ndarray:
        """Boolean array (num_envs, n_actions): the actions the shield permits in each
        sub-environment's current observation (a new array on every call).

        Rows where nothing is permitted hold the least risky available action(s), as in
        :meth:`ShieldWrapper.action_masks`; rows about to autoreset (``NEXT_STEP``, their
        action is ignored) permit every action.
        """
        if self._needs_reset:
            raise gym.error.ResetNeeded(
                "Cannot call VectorShieldWrapper.action_masks before reset()")
        risk, permitted = self._score()
        masks = permitted.copy()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            masks[self._autoreset] = True
        for i in np.flatnonzero(~masks.any(axis=1)):
            masks[i] = _fallback_mask(risk[i], self._env_mask[i])
        return masks
