"""Stable-Baselines3 callbacks of the shielded learners (this module imports SB3).

:class:`ShieldCallback` is the shield's side of an SB3 training run on a
:class:`~shieldkit.wrappers.ShieldWrapper` environment; :class:`StopTrainingOnMaxSteps`
ends training at an exact number of environment steps. Both are ordinary
``BaseCallback`` subclasses: combine them with your own in a ``CallbackList``.

>>> from stable_baselines3.common.callbacks import BaseCallback
>>> issubclass(ShieldCallback, BaseCallback)
True

**Learning from the executed action.** SB3 stores the action its policy proposed; the
tabular agents learn from the action the shield executed. ``learn_from="executed"``
makes SB3's buffer hold the executed one, through public attributes only: when the
callback is told of a step (``on_step``, after ``env.step`` and before SB3 stores the
step), it reads the step's ``info["shield"]`` (``self.locals["infos"]``, read only) and
the row SB3 is about to store it in (``buffer.pos``). Once the step is stored (at the
next ``on_step`` or ``on_rollout_end``, which SB3 calls before it updates the policy),
the callback writes the executed action into ``buffer.actions`` at that row, and for an
on-policy algorithm the executed action's log-probability under the current policy into
``buffer.log_probs`` (from the rollout's own logits when they are for the stored
observation, else a forward pass of ``policy.get_distribution``). A row that does not
hold the proposal the wrapper reports raises ``RuntimeError`` rather than being
overwritten. Nothing of ``collect_rollouts``' local variables is changed, and any buffer
class works (dict observations, n-step, a replay buffer of your own).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import obs_as_tensor

from shieldkit._validation import check_choice, check_int
from shieldkit.errors import InvalidInputError
from shieldkit.info import EXECUTED, PROPOSED, shield_report
from shieldkit.learners.preferences import ModelPreferences

#: A step whose stored action must change: (row, [(env, proposed, executed)], snapshot).
_Pending = tuple[int, list[tuple[int, int, int]], Any]


class ShieldCallback(BaseCallback):
    """The shield's side of training an SB3 model on a ShieldWrapper environment.

    Parameters
    ----------
    preferences : ModelPreferences, optional
        The wrapper's ``preferences=`` source. The callback binds it to the model,
        hooks the model's forward passes at training start (so that a blocked proposal
        reuses the Q-values or logits SB3 has just computed), forgets the cached output
        at every rollout start (the weights change only between rollouts) and removes
        the hooks at training end. SB3 does not end a ``learn`` that raises: call
        ``preferences.detach()`` in a ``finally`` (as
        :meth:`~shieldkit.learners.sb3.SB3Learner.run` does).
    learn_from : {"executed", "proposed"}, default "executed"
        Which action the model's buffer holds for a step the shield changed (see the
        module docstring): the executed one (on-policy algorithms: with its
        log-probability under the current policy), or SB3's own, the proposed one.
    verbose : int, default 0

    Raises
    ------
    InvalidInputError
        ``preferences`` is not a ModelPreferences, or ``learn_from`` is unknown.
    RuntimeError
        During training: ``learn_from="executed"`` with an algorithm that is neither
        on- nor off-policy, a step without ``info["shield"]``, or a buffer row that does
        not hold the proposal.

    Examples
    --------
    >>> callback = ShieldCallback(learn_from="executed")
    >>> callback.learn_from
    'executed'
    """

    def __init__(self, preferences: ModelPreferences | None = None, *,
                 learn_from: str = "executed", verbose: int = 0):
        super().__init__(verbose=verbose)
        if preferences is not None and not isinstance(preferences, ModelPreferences):
            raise InvalidInputError(f"preferences == {preferences!r}, must be a "
                                    f"ModelPreferences or None")
        self.preferences = preferences
        self.learn_from = check_choice(learn_from, "learn_from", ("executed", "proposed"))
        self.replaced = 0  # stored actions replaced by the executed ones
        self._buffer: Any = None
        self._on_policy = False
        self._pending: _Pending | None = None

    def _on_training_start(self) -> None:
        model = self.model
        if self.preferences is not None:
            if self.preferences.model is not model:
                self.preferences.bind(model)
            self.preferences.attach()
        self._pending = None
        if self.learn_from != "executed":
            return
        if isinstance(model, OnPolicyAlgorithm):
            self._buffer, self._on_policy = model.rollout_buffer, True
        elif isinstance(model, OffPolicyAlgorithm):
            self._buffer, self._on_policy = model.replay_buffer, False
        else:
            raise RuntimeError(f"ShieldCallback(learn_from='executed') needs an on- or "
                               f"off-policy SB3 algorithm, got {type(model).__name__}; "
                               f"use learn_from='proposed'")

    def _on_rollout_start(self) -> None:
        if self.preferences is not None:
            self.preferences.invalidate()  # the policy was (or may have been) updated

    def _on_step(self) -> bool:
        self._store_executed()  # the previous step is in the buffer now
        if self._buffer is not None:
            self._pending = self._changed(self.locals["infos"])
        return True

    def _on_rollout_end(self) -> None:
        self._store_executed()  # before SB3 trains on the rollout

    def _on_training_end(self) -> None:
        self._pending = None  # the step training stopped at is never stored
        self._buffer = None
        if self.preferences is not None:
            self.preferences.detach()

    def _changed(self, infos: list[dict[str, Any]]) -> _Pending | None:
        """The step's environments whose executed action is not the proposal."""
        changes = []
        for env, info in enumerate(infos):
            decision = shield_report(info)
            if decision is None:
                raise RuntimeError("ShieldCallback(learn_from='executed'): a step without "
                                   "info['shield']; train on a ShieldWrapper environment")
            if decision[EXECUTED] != decision[PROPOSED]:
                changes.append((env, int(decision[PROPOSED]), int(decision[EXECUTED])))
        if not changes:
            return None
        snapshot = (self.preferences.snapshot()
                    if self._on_policy and self.preferences is not None else None)
        return int(self._buffer.pos), changes, snapshot

    def _store_executed(self) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        row, changes, snapshot = pending
        actions = self._buffer.actions
        for env, proposed, executed in changes:
            stored = actions[row, env].reshape(-1)
            if stored.size != 1 or stored[0] != proposed:
                raise RuntimeError(
                    f"ShieldCallback: buffer row {row} (env {env}) holds {stored}, not the "
                    f"proposed action {proposed}: this Stable-Baselines3 version does not "
                    f"store a step at buffer.pos; use learn_from='proposed'")
            actions[row, env] = executed
        self.replaced += len(changes)
        if self._on_policy:
            self._store_log_probs(row, changes, snapshot)

    def _store_log_probs(self, row: int, changes: list[tuple[int, int, int]],
                         snapshot: Any) -> None:
        """log pi(executed | stored observation) for the changed environments of a row."""
        import torch

        buffer = self._buffer
        observations = buffer.observations
        obs = ({key: value[row] for key, value in observations.items()}
               if isinstance(observations, dict) else observations[row])
        if len(changes) == 1 and buffer.n_envs == 1 and snapshot is not None:
            assert self.preferences is not None  # a snapshot comes from the preferences
            reused = self.preferences.log_prob(obs, changes[0][2], snapshot)
            if reused is not None:  # the rollout's logits of this very observation
                buffer.log_probs[row, 0] = reused.item()
                return
        policy = self.model.policy
        if not isinstance(policy, ActorCriticPolicy):
            raise RuntimeError(f"ShieldCallback(learn_from='executed'): an on-policy "
                               f"algorithm with a {type(policy).__name__}, not an "
                               f"ActorCriticPolicy; use learn_from='proposed'")
        executed = np.asarray(buffer.actions[row]).reshape(-1).astype(np.int64)
        with torch.no_grad():
            distribution = policy.get_distribution(obs_as_tensor(obs, self.model.device))
            fresh = distribution.log_prob(torch.as_tensor(executed, device=self.model.device))
        fresh_np = fresh.cpu().numpy()
        for env, _, _ in changes:
            buffer.log_probs[row, env] = fresh_np[env]


class StopTrainingOnMaxSteps(BaseCallback):
    """Stop training after ``max_steps`` environment steps of this ``learn`` call
    (counted over all environments, as ``num_timesteps``). ``learn(total_timesteps)``
    alone runs to the end of a rollout, past ``total_timesteps``.

    Parameters
    ----------
    max_steps : int
        >= 1.
    verbose : int, default 0

    Raises
    ------
    InvalidInputError
        ``max_steps`` is not an int >= 1.
    """

    def __init__(self, max_steps: int, verbose: int = 0):
        super().__init__(verbose=verbose)
        self.max_steps = check_int(max_steps, "max_steps", min_value=1)
        self._start = 0

    def _on_training_start(self) -> None:
        self._start = self.num_timesteps

    def _on_step(self) -> bool:
        return self.num_timesteps - self._start < self.max_steps


__all__ = ["ShieldCallback", "StopTrainingOnMaxSteps"]
