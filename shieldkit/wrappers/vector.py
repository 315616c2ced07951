"""A Gymnasium vector wrapper: one shield over every sub-environment, one predictor call
per step, correct across autoreset."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from shieldkit.errors import InvalidInputError
from shieldkit.info import (
    ACTION_MASK,
    AUTORESET,
    COST,
    EXECUTED,
    INTERVENED,
    NO_SAFE_ACTION,
    PROPOSED,
    RISK,
    SHIELD,
    UNSAFE,
)
from shieldkit.shield import Shield
from shieldkit.wrappers._common import (
    PreferenceSource,
    UnsafePredicate,
    check_callable,
    check_shield,
    observation_row,
)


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

    Each step scores every (sub-environment observation, action) row with ONE predictor
    call (a batch of ``num_envs * n_actions`` rows, :meth:`Shield.score_observations`),
    then the shield decides every sub-environment's action in one
    :meth:`Shield.decide_batch` (the rule, fallback, fail-closed checks and counters of
    :meth:`Shield.decide`). ``action_masks()`` and the next ``step`` share that one call.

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
    preferences : callable ``observations -> array (num_envs, n_actions)``, optional
        The learner's preferences for the batch of observations (for the "best"
        fallback).

    Notes
    -----
    ``info["shield"]`` holds arrays over sub-environments: ``proposed``, ``executed``
    (int64, (num_envs,)), ``risk`` (float64, (num_envs, n_actions); NaN in autoreset
    rows), ``intervened``, ``no_safe_action``, ``autoreset`` (bool, (num_envs,)), and
    each entry of a stateful shield's :meth:`~shieldkit.shield.Shield.memory_info` per
    sub-environment (a risk budget's ``budget``, a specification's ``automaton_state``);
    ``info["_shield"]`` is all True. ``info["cost"]`` (float64, (num_envs,)) is kept or
    added as for :class:`ShieldWrapper`, with ``info["_cost"]``.
    """

    def __init__(self, env: VectorEnv, shield: Shield, *,
                 unsafe: UnsafePredicate | None = None,
                 preferences: PreferenceSource | None = None):
        super().__init__(env)
        self.shield = check_shield(shield, env.single_action_space, "VectorShieldWrapper")
        self.unsafe = check_callable(unsafe, "unsafe",
                                     "(state, action, next_state, reward) -> bool")
        self.preferences = check_callable(preferences, "preferences",
                                          "observations -> array (num_envs, n_actions)")
        self.autoreset_mode = _autoreset_mode(env)
        n, k = self.num_envs, shield.n_actions
        self._n_actions = k
        self._envs = np.arange(n)
        self._obs: Any = None
        self._autoreset = np.zeros(n, dtype=bool)
        self._env_mask = np.ones((n, k), dtype=bool)
        self._has_env_mask = False
        self._scores: tuple[np.ndarray, np.ndarray] | None = None
        self._needs_reset = True

    # ------------------------------------------------------------------ env masks
    def _update_env_mask(self, info: dict[str, Any], rows: np.ndarray | None = None) -> None:
        mask = info.get(ACTION_MASK)
        if mask is None:
            if rows is None:
                self._env_mask[:] = True
                self._has_env_mask = False
            else:
                self._env_mask[rows] = True
            return
        mask = np.asarray(mask, dtype=bool).reshape(self.num_envs, self._n_actions)
        present = np.asarray(info.get(f"_{ACTION_MASK}", np.ones(self.num_envs, dtype=bool)),
                             dtype=bool)
        if rows is not None:
            present = present & rows
            self._env_mask[rows & ~present] = True
        else:
            self._env_mask[~present] = True
        self._env_mask[present] = mask[present]
        self._has_env_mask = bool(self._has_env_mask or present.any())

    # ------------------------------------------------------------------ scoring
    def _decided(self) -> np.ndarray | None:
        """Rows the shield decides: under NEXT_STEP a row about to autoreset ignores its
        action, so it is neither scored nor decided. None: every row."""
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._autoreset.any():
            return ~self._autoreset
        return None

    def _score(self) -> tuple[np.ndarray, np.ndarray]:
        """Risk (num_envs, n_actions) and the shield's permitted mask of the current
        observations, from one predictor call over the decided rows; cached per step."""
        if self._scores is not None:
            return self._scores
        n, k = self.num_envs, self._n_actions
        decided = self._decided()
        if decided is None:
            risk, permitted = self.shield.score_observations(self._obs, envs=self._envs)
        else:
            risk = np.full((n, k), np.nan)
            permitted = np.zeros((n, k), dtype=bool)
            rows = np.flatnonzero(decided)
            if len(rows):
                risk[rows], permitted[rows] = self.shield.score_observations(
                    [observation_row(self._obs, i) for i in rows.tolist()], envs=rows)
        risk.setflags(write=False)
        permitted.setflags(write=False)
        self._scores = (risk, permitted)
        return self._scores

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        # Read before the call: Gymnasium's vector envs pop "reset_mask" from options.
        reset_mask = None if options is None else options.get("reset_mask")
        # VectorEnv.reset is typed seed: int | None; Sync/AsyncVectorEnv take a list too.
        obs, info = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        if reset_mask is not None and self.autoreset_mode == AutoresetMode.DISABLED:
            rows = np.asarray(reset_mask, dtype=bool)
            self._autoreset[rows] = False
            self._update_env_mask(info, rows)
        else:
            rows = np.ones(self.num_envs, dtype=bool)
            self._autoreset[:] = False
            self._update_env_mask(info)
        for i in np.flatnonzero(rows).tolist():
            self.shield.start_episode(observation_row(obs, i), env=i)
        self._obs = obs
        self._scores = None
        self._needs_reset = False
        return obs, info

    def step(self, actions: Any
             ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call VectorShieldWrapper.step before reset()")
        proposed = np.asarray(actions)
        n, k = self.num_envs, self._n_actions
        if (proposed.shape != (n,) or proposed.dtype.kind not in "iu"
                or (n and (proposed.min() < 0 or proposed.max() >= k))):
            raise InvalidInputError(f"actions == {actions!r}, must be {n} ints in [0, {k})")
        decided = self._decided()
        obs = self._obs
        prefs = None if self.preferences is None else self.preferences(obs)
        scores = self._score()
        batch = self.shield.decide_batch(
            obs, proposed, preferences=prefs, decided=decided, scores=scores,
            action_masks=self._env_mask if self._has_env_mask else None, envs=self._envs)
        executed = batch.action
        autoreset = ~batch.decided
        next_obs, rewards, terminations, truncations, info = self.env.step(executed)
        self._advance_shield(obs, executed, next_obs, info, autoreset,
                             np.logical_or(terminations, truncations))
        info[SHIELD] = {PROPOSED: batch.proposed, EXECUTED: executed, RISK: scores[0],
                        INTERVENED: batch.overridden, NO_SAFE_ACTION: batch.no_safe_action,
                        AUTORESET: autoreset}
        memories = [self.shield.memory_info(env=i) for i in range(self.num_envs)]
        for key in memories[0]:
            info[SHIELD][key] = np.array([memory[key] for memory in memories])
        info[f"_{SHIELD}"] = np.ones(self.num_envs, dtype=bool)
        if COST not in info:
            info[COST] = self._costs(obs, executed, next_obs, rewards, info, autoreset)
            info[f"_{COST}"] = np.ones(self.num_envs, dtype=bool)
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and "final_info" in info:
            self._final_values(info, COST)
        ended = np.logical_or(terminations, truncations)
        self._obs = next_obs
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        self._update_env_mask(info)
        self._scores = None
        return next_obs, rewards, terminations, truncations, info

    def _advance_shield(self, obs: Any, executed: np.ndarray, next_obs: Any,
                        info: dict[str, Any], autoreset: np.ndarray, ended: np.ndarray
                        ) -> None:
        """The shield's episode contract per sub-environment: ``observe`` every decided
        step (towards the final observation when the row reset in the same step), then
        ``start_episode`` where a new episode began (an autoreset row under NEXT_STEP,
        an ended row under SAME_STEP)."""
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        final_obs = info.get("final_obs") if same_step else None
        for i in range(self.num_envs):
            if autoreset[i]:
                self.shield.start_episode(observation_row(next_obs, i), env=i)
                continue
            restarted = same_step and bool(ended[i])
            after = (observation_row(final_obs, i) if restarted and final_obs is not None
                     else observation_row(next_obs, i))
            self.shield.observe(observation_row(obs, i), int(executed[i]), after,
                                info=None, env=i)
            if restarted:
                self.shield.start_episode(observation_row(next_obs, i), env=i)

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
        if UNSAFE in info or UNSAFE in final:
            unsafe = np.zeros(n, dtype=bool)
            if UNSAFE in info:
                present = np.asarray(info.get(f"_{UNSAFE}", np.ones(n, bool)), dtype=bool)
                unsafe[present] = np.asarray(info[UNSAFE], dtype=bool)[present]
            if UNSAFE in final:
                present = np.asarray(final.get(f"_{UNSAFE}", ended), dtype=bool) & ended
                unsafe[present] = np.asarray(final[UNSAFE], dtype=bool)[present]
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

        Rows where nothing is permitted hold what the shield would execute there
        (:meth:`Shield.none_permitted_mask`), as in :meth:`ShieldWrapper.action_masks`;
        rows about to autoreset (``NEXT_STEP``, their action is ignored) permit every
        action.
        """
        if self._needs_reset:
            raise gym.error.ResetNeeded(
                "Cannot call VectorShieldWrapper.action_masks before reset()")
        risk, permitted = self._score()
        masks = permitted & self._env_mask if self._has_env_mask else permitted.copy()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            masks[self._autoreset] = True
        for i in np.flatnonzero(~masks.any(axis=1)).tolist():
            masks[i] = self.shield.none_permitted_mask(observation_row(self._obs, i),
                                                       risk[i], self._env_mask[i])
        return masks
