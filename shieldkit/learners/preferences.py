"""The preferences of a Stable-Baselines3 model, for the shield's "best" fallback.

:class:`ModelPreferences` is the ``preferences=`` source of
:class:`~shieldkit.wrappers.ShieldWrapper` for a model being trained: a DQN's Q-values,
a policy's action probabilities. A forward pass per blocked step would cost more than
the rest of the gate, so the source reuses the one SB3 has just made: the model chose
its action from exactly the observation the shield is deciding in, with exactly the
current weights. A cached output is used only when both hold: the observation is equal,
and the weights have not changed since (SB3 updates them only between rollouts, and
:class:`~shieldkit.learners.callbacks.ShieldCallback` calls
:meth:`ModelPreferences.invalidate` at every rollout start). Otherwise the source
computes afresh, so the answer is always what a fresh forward pass gives.

The forward hooks exist only between :meth:`ModelPreferences.attach` and
:meth:`ModelPreferences.detach` (the callback's training start and end; the learner also
detaches when ``learn`` raises): a model used after training is not hooked.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: ``log_prob``'s default snapshot: the cache as it is now.
_CURRENT: Any = object()


class ModelPreferences:
    """``observation -> preferences`` read from a model being trained.

    Parameters
    ----------
    algorithm : {"dqn", "ppo", "a2c", "maskable-ppo"}
        DQN: Q-values; the others: action probabilities.

    Attributes
    ----------
    reused, computed : int
        Queries answered from SB3's own forward pass, and by a fresh one.
    """

    def __init__(self, algorithm: str):
        self.algorithm = algorithm
        self.model: Any = None
        self.reused = 0
        self.computed = 0
        self._cached: tuple[Any, Any] | None = None  # (observation tensor, output tensor)
        self._pending: Any = None
        self._handles: list[Any] = []

    def bind(self, model: Any) -> None:
        """Read ``model`` from now on (it needs the wrapped environment to be built, so
        it comes after the wrapper). Without :meth:`attach`, every query is a fresh
        forward pass."""
        self.detach()
        self.model = model

    def attach(self) -> None:
        """Hook the bound model's forward passes, so that a query in the observation
        SB3 has just evaluated reuses that output. Call :meth:`invalidate` whenever the
        weights change and :meth:`detach` when done; attaching twice hooks once.

        Raises
        ------
        RuntimeError
            No model is bound (:meth:`bind` first).
        """
        if self.model is None:
            raise RuntimeError("ModelPreferences.attach() before bind(model)")
        if self._handles:
            return
        policy = self.model.policy
        if self.algorithm == "dqn":
            self._handles = [policy.q_net.register_forward_hook(self._q_values_hook)]
        else:
            # The rollout calls policy(obs); its action_net gives the logits. Other calls
            # of action_net (training, evaluation) come without a pending observation.
            self._handles = [policy.register_forward_pre_hook(self._policy_pre_hook),
                             policy.action_net.register_forward_hook(self._logits_hook)]

    def detach(self) -> None:
        """Remove the forward hooks (if any) and forget the cached output."""
        handles, self._handles = self._handles, []
        for handle in handles:
            handle.remove()
        self.invalidate()

    @property
    def attached(self) -> bool:
        """Whether the model's forward passes are hooked (between attach and detach)."""
        return bool(self._handles)

    def invalidate(self) -> None:
        """Forget the cached output: the weights have changed (or are about to)."""
        self._cached = None
        self._pending = None

    def snapshot(self) -> Any:
        """The cached forward pass as it is now (an opaque value, or None), for a later
        :meth:`log_prob` after newer passes have replaced it."""
        return self._cached

    def _q_values_hook(self, module: Any, args: tuple, output: Any) -> None:
        if len(args) == 1 and _is_single(args[0]) and output.shape[0] == 1:
            self._cached = (args[0], output[0])

    def _policy_pre_hook(self, module: Any, args: tuple) -> None:
        self._pending = args[0] if len(args) >= 1 and _is_single(args[0]) else None

    def _logits_hook(self, module: Any, args: tuple, output: Any) -> None:
        obs, self._pending = self._pending, None
        if obs is not None and output.shape[0] == 1:
            self._cached = (obs, output[0])  # converted when asked

    def _reusable(self, observation: Any, cached: Any) -> Any:
        """The output SB3 computed for ``observation`` (in ``cached``), or None."""
        if cached is not None and _same(cached[0], observation):
            return cached[1]
        return None

    def __call__(self, observation: Any) -> np.ndarray:
        import torch

        output = self._reusable(observation, self._cached)
        if output is not None:
            self.reused += 1
            if self.algorithm == "dqn":
                return np.asarray(output.numpy(), dtype=np.float64)
            logits = output.numpy().astype(np.float64)
            probs = np.exp(logits - logits.max())
            return probs / probs.sum()
        self.computed += 1
        policy = self.model.policy
        with torch.no_grad():
            tensor, _ = policy.obs_to_tensor(observation)
            if self.algorithm == "dqn":
                values = policy.q_net(tensor)[0]
            else:
                values = policy.get_distribution(tensor).distribution.probs[0]
        return np.asarray(values.numpy(), dtype=np.float64)

    def log_prob(self, observation: Any, action: int, snapshot: Any = _CURRENT) -> Any:
        """log pi(action | observation) under the policy, a 0-d tensor, from the logits
        of the rollout's own forward pass when they are for ``observation`` (the same
        arithmetic as torch's ``Categorical``), else None.

        Parameters
        ----------
        observation : array
            One observation, as the rollout buffer stores it.
        action : int
        snapshot : optional
            A value of :meth:`snapshot` taken earlier; default: the current cache.
        """
        cached = self._cached if snapshot is _CURRENT else snapshot
        logits = None if self.algorithm == "dqn" else self._reusable(observation, cached)
        if logits is None:
            return None
        return (logits - logits.logsumexp(-1, keepdim=True))[int(action)]


def _is_single(tensor: Any) -> bool:
    """A tensor holding one observation (dict observations are not cached)."""
    return hasattr(tensor, "shape") and len(tensor.shape) >= 1 and tensor.shape[0] == 1


def _same(tensor: Any, observation: Any) -> bool:
    """Whether a batch of one observation (a tensor) holds ``observation``'s values."""
    try:
        if observation.__class__ is int or isinstance(observation, np.integer):
            return bool(tensor.numel() == 1 and tensor.item() == observation)
        return bool(np.array_equal(tensor.numpy().reshape(-1),
                                   np.asarray(observation).reshape(-1)))
    except (TypeError, ValueError, RuntimeError):
        return False
