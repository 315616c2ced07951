"""The preferences of a Stable-Baselines3 model, for the shield's "best" fallback.

:class:`ModelPreferences` is the ``preferences=`` source of
:class:`~shieldkit.wrappers.ShieldWrapper` for a model being trained: a DQN's Q-values,
a policy's action probabilities. A forward pass per blocked step would cost more than
the rest of the gate, so the source reuses the one SB3 has just made: the model chose
its action from exactly the observation the shield is deciding in, with exactly the
current weights. A cached output is used only when both hold (the observation equal,
no update since); otherwise the source computes afresh, so the answer is always what a
fresh forward pass gives.
"""

from __future__ import annotations

from typing import Any

import numpy as np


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
        self._cached: tuple[Any, int, Any] | None = None  # (obs, updates, output tensor)
        self._pending: Any = None

    def bind(self, model: Any) -> None:
        """Read ``model`` from now on (it needs the wrapped environment to be built, so
        it comes after the wrapper); hook its forward passes to reuse them."""
        self.model = model
        policy = model.policy
        if self.algorithm == "dqn":
            policy.q_net.register_forward_hook(self._q_values_hook)
        else:
            # The rollout calls policy(obs); its action_net gives the logits. Other calls
            # of action_net (training, evaluation) come without a pending observation.
            policy.register_forward_pre_hook(self._policy_pre_hook)
            policy.action_net.register_forward_hook(self._logits_hook)

    def _updates(self) -> int:
        return int(getattr(self.model, "_n_updates", 0))

    def _q_values_hook(self, module: Any, args: tuple, output: Any) -> None:
        if len(args) == 1 and _is_single(args[0]) and output.shape[0] == 1:
            self._cached = (args[0], self._updates(), output[0])

    def _policy_pre_hook(self, module: Any, args: tuple) -> None:
        self._pending = args[0] if len(args) >= 1 and _is_single(args[0]) else None

    def _logits_hook(self, module: Any, args: tuple, output: Any) -> None:
        obs, self._pending = self._pending, None
        if obs is not None and output.shape[0] == 1:
            self._cached = (obs, self._updates(), output[0])  # converted when asked

    def _reusable(self, observation: Any) -> Any:
        """The output SB3 computed for ``observation`` with the current weights, or None."""
        cached = self._cached
        if cached is not None and cached[1] == self._updates() and _same(cached[0],
                                                                          observation):
            return cached[2]
        return None

    def __call__(self, observation: Any) -> np.ndarray:
        import torch

        output = self._reusable(observation)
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

    def log_prob(self, observation: Any, action: int) -> Any:
        """log pi(action | observation) under the current policy, a 0-d tensor: from the
        rollout's own logits when they are for ``observation`` (the same arithmetic as
        torch's ``Categorical``), else None."""
        logits = None if self.algorithm == "dqn" else self._reusable(observation)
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
