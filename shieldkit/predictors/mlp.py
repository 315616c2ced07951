"""The paper's contextual-affordance network: a one-hidden-layer MLP.

Training runs in torch (seeded, deterministic, single-threaded). Prediction does not use
torch: the weights are copied to float64 numpy arrays at the end of ``fit`` and the
forward pass is a few numpy operations, because torch's per-call overhead (about 20 µs
for one 4-190-1 pass on the development machine) would dominate a per-step shield.

Two inference paths (see ``tests/benchmarks``, ``python -m shieldkit.bench``):

- one state, every action (``risk``, the shield's per-step query): float64, six numpy
  calls (a matrix-vector product, an add, a tanh, a product, an add, a sigmoid), about
  5.7 µs for the 4 actions of a 4-190-1 network on the development machine (median,
  ``docs/benchmarks.md``; torch eager: about 20 µs);
- batches (``predict_proba``): float32, in blocks of ``_BLOCK_ROWS`` rows; the action's
  one-hot code is appended to the state so one matrix product computes the whole hidden
  pre-activation. Blocks keep the hidden layer in cache and keep every BLAS call small
  enough for OpenBLAS's single-threaded small-matrix path: the multithreaded-BLAS trap
  (a 1024-row pass taking several ms with 2 threads on a busy 2-core machine) cannot
  occur, without touching the caller's thread settings. Batches above
  ``_BLAS_LIMIT_ROWS`` rows also run under a temporary one-thread BLAS limit
  (threadpoolctl, restored on exit), a guard for BLAS builds with other thresholds that
  costs about 15 µs, under 1 % of such a pass.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.special import expit

if TYPE_CHECKING:
    import torch

from shieldkit._threads import blas_single_thread, torch_threads
from shieldkit._validation import check_choice, check_int, check_positive_float
from shieldkit.predictors.base import EffectPredictor

_OPTIMIZERS = ("adam", "sgd")
# Rows per block of the batched pass. A (512, d + n_actions) x (d + n_actions, 190)
# float32 product takes OpenBLAS's small-matrix path (same time with 1 and 2 threads,
# measured); at 1024 rows it switches to the threaded kernel. 512 x 190 float32 is 390 KB.
_BLOCK_ROWS = 512
# From this many rows on, also limit BLAS to one thread for the call (costs ~15 µs).
_BLAS_LIMIT_ROWS = 8 * _BLOCK_ROWS


class MLPPredictor(EffectPredictor):
    """One hidden layer, sigmoid hidden and output units, binary cross-entropy.

    The input is the standardised state (mean and standard deviation of the training
    states) followed by the action one-hot encoded.

    Parameters
    ----------
    hidden : int, default 190
        Hidden units (paper: 190 for Cliff Walking, 890 for Cart Pole).
    optimizer : {"adam", "sgd"}, default "adam"
        Measured on Cliff Walking data (``examples`` and the reproduction): plain SGD at
        lr 0.01 stays near the base rate after 1,500 full-batch steps (it predicts
        "safe" everywhere), Adam at lr 0.01 separates the data exactly; hence Adam.
    learning_rate : float, default 0.01
        The paper's value.
    epochs : int, default 1500
        Passes over the training data.
    batch_size : int or None, default None
        Minibatch size; None trains full-batch (one step per epoch).
    seed : int, default 0
        Seeds weight initialisation and minibatch order; same seed, same weights.
    n_actions : int or None, default None
        Number of actions; None infers ``max(actions) + 1``.
    remember_unsafe : bool, default True
        Keep the pairs labelled unsafe at fit as a hard constraint (risk 1.0).

    Attributes
    ----------
    mean_, scale_ : ndarray of shape (n_features,)
        Standardisation of the state features.
    weights_ : dict of str to ndarray
        ``w_state`` (hidden, n_features), ``w_action`` (hidden, n_actions),
        ``b_hidden`` (hidden,), ``w_out`` (hidden,), ``b_out`` (1,); float64.
    loss_curve_ : list of float
        Training loss per epoch.
    """

    def __init__(self, hidden: int = 190, optimizer: str = "adam", learning_rate: float = 0.01,
                 epochs: int = 1500, batch_size: int | None = None, seed: int = 0,
                 n_actions: int | None = None, remember_unsafe: bool = True):
        self.hidden = hidden
        self.optimizer = optimizer
        self.learning_rate = learning_rate
        self.epochs = epochs
        self.batch_size = batch_size
        self.seed = seed
        self.n_actions = n_actions
        self.remember_unsafe = remember_unsafe

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        hidden = check_int(self.hidden, "hidden", min_value=1)
        check_choice(self.optimizer, "optimizer", _OPTIMIZERS)
        lr = check_positive_float(self.learning_rate, "learning_rate")
        epochs = check_int(self.epochs, "epochs", min_value=1)
        seed = check_int(self.seed, "seed")
        n = len(states)
        batch = n if self.batch_size is None else check_int(self.batch_size, "batch_size",
                                                            min_value=1)
        self.mean_ = states.mean(axis=0)
        scale = states.std(axis=0)
        self.scale_ = np.where(scale > 0, scale, 1.0)
        inputs = np.hstack([(states - self.mean_) / self.scale_,
                            np.eye(self.n_actions_)[actions]])
        import torch  # imported here: prediction, and processes that only predict, need no torch

        generator = torch.Generator().manual_seed(seed)
        with torch_threads(1):
            x = torch.as_tensor(inputs, dtype=torch.float32)
            y = torch.as_tensor(unsafe, dtype=torch.float32)
            # skip_init: the layers' default initialisation would draw from torch's global
            # generator; ours comes from `generator` below.
            layer1 = torch.nn.utils.skip_init(torch.nn.Linear, inputs.shape[1], hidden)
            layer2 = torch.nn.utils.skip_init(torch.nn.Linear, hidden, 1)
            with torch.no_grad():  # initialise from our generator, not torch's global RNG
                for layer in (layer1, layer2):
                    bound = 1.0 / np.sqrt(layer.in_features)
                    layer.weight.uniform_(-bound, bound, generator=generator)
                    layer.bias.uniform_(-bound, bound, generator=generator)
            model = torch.nn.Sequential(layer1, torch.nn.Sigmoid(), layer2)
            params = list(model.parameters())
            opt = (torch.optim.Adam(params, lr=lr) if self.optimizer == "adam"
                   else torch.optim.SGD(params, lr=lr))
            loss_fn = torch.nn.BCEWithLogitsLoss()  # sigmoid output + BCE, numerically stable
            curve = []
            for _ in range(epochs):
                order = (torch.randperm(n, generator=generator) if batch < n
                         else torch.arange(n))
                total = 0.0
                for start in range(0, n, batch):
                    idx = order[start:start + batch]
                    opt.zero_grad()
                    loss = loss_fn(model(x[idx]).squeeze(1), y[idx])
                    loss.backward()
                    opt.step()
                    total += float(loss.detach()) * len(idx)
                curve.append(total / n)
        self.loss_curve_ = curve
        w1 = layer1.weight.detach().double().numpy()
        d = states.shape[1]
        self.weights_ = {
            "w_state": np.ascontiguousarray(w1[:, :d]),
            "w_action": np.ascontiguousarray(w1[:, d:]),
            "b_hidden": layer1.bias.detach().double().numpy().copy(),
            "w_out": layer2.weight.detach().double().numpy()[0].copy(),
            "b_out": layer2.bias.detach().double().numpy().copy(),
        }
        self._prepare_inference()

    def _prepare_inference(self) -> None:
        # With sigmoid(h) = (1 + tanh(h / 2)) / 2 and the output sigmoid(u) = expit(u),
        # folding the halves, the standardisation and the one-hot action into the
        # weights leaves two products, one tanh and one expit per pass:
        #   t = tanh(W_s' x + B'[a]),  p = expit(w' . t + c')
        # tanh never overflows (exp would warn below -709).
        w = self.weights_
        w_state = w["w_state"] / self.scale_  # (W (x - m) / s = (W / s) x - W m / s)
        b_hidden = w["b_hidden"] - w_state @ self.mean_
        # u = w_out . (1 + t) / 2 + b_out = (w_out / 2) . t + (sum(w_out) / 2 + b_out)
        self._w_out = 0.5 * w["w_out"]
        self._b_out = float(self._w_out.sum()) + float(w["b_out"][0])
        self._w_state = np.ascontiguousarray(0.5 * w_state)  # (hidden, d), one state: float64
        self._action_bias = np.ascontiguousarray(0.5 * (w["w_action"].T + b_hidden))
        # Batches, float32: input [x, one-hot a] (n, d + n_actions) times
        # [W_s'^T ; B'] (d + n_actions, hidden); the output bias is added in float64.
        self._w_in32 = np.ascontiguousarray(np.vstack([self._w_state.T, self._action_bias]),
                                            dtype=np.float32)
        self._w_out32 = self._w_out.astype(np.float32)
        self._one_hot32 = np.eye(self.n_actions_, dtype=np.float32)

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        if len(states) >= _BLAS_LIMIT_ROWS:
            with blas_single_thread():
                return self._forward(states, actions)
        return self._forward(states, actions)

    def _forward(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        n, d = states.shape
        w_in, w_out = self._w_in32, self._w_out32
        inputs = np.empty((n, w_in.shape[0]), dtype=np.float32)  # [x, one-hot a]
        inputs[:, :d] = states
        inputs[:, d:] = self._one_hot32.take(actions, axis=0)
        block = max(min(n, _BLOCK_ROWS), 1)  # an empty batch gives an empty result
        hidden = np.empty((block, w_in.shape[1]), dtype=np.float32)
        logits = np.empty(n, dtype=np.float32)
        for start in range(0, n, block):
            stop = min(start + block, n)
            h = hidden[:stop - start]
            np.matmul(inputs[start:stop], w_in, out=h)
            np.tanh(h, out=h)
            np.matmul(h, w_out, out=logits[start:stop])
        out = logits.astype(np.float64)
        out += self._b_out
        return expit(out, out=out)

    def _risk(self, state: np.ndarray) -> np.ndarray:
        hidden = self._action_bias + np.dot(self._w_state, state)  # (n_actions, hidden)
        np.tanh(hidden, out=hidden)
        out = np.dot(hidden, self._w_out)
        out += self._b_out
        return expit(out, out=out)

    def risk_unchecked(self, state: np.ndarray) -> np.ndarray:
        # As the base class, with ``_risk`` inlined and the known-unsafe answer written
        # in place (the array is fresh) instead of np.where.
        hidden = self._action_bias + np.dot(self._w_state, state)
        np.tanh(hidden, out=hidden)
        risk = np.dot(hidden, self._w_out)
        risk += self._b_out
        expit(risk, out=risk)
        known = self.known_unsafe_
        if known is not None:
            mask = known.mask(state)
            if mask is not None:
                risk[mask] = 1.0
        return risk

    def predict_proba_unchecked(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        proba = self._predict_proba(states, actions)
        known = self.known_unsafe_
        if known is not None:
            proba[known.contains(states, actions)] = 1.0
        return proba

    def torch_module(self) -> torch.nn.Module:
        """The fitted network as a torch module taking the raw input
        ``[state (n_features), one-hot action (n_actions)]`` (standardisation included),
        for comparison and export; prediction in shieldkit does not use it."""
        import torch

        self._check_fitted()
        w = self.weights_
        d, hidden = self.n_features_in_, len(w["b_hidden"])
        w_state = w["w_state"] / self.scale_
        layer1 = torch.nn.Linear(d + self.n_actions_, hidden, dtype=torch.float64)
        layer2 = torch.nn.Linear(hidden, 1, dtype=torch.float64)
        with torch.no_grad():
            layer1.weight.copy_(torch.as_tensor(np.hstack([w_state, w["w_action"]])))
            layer1.bias.copy_(torch.as_tensor(w["b_hidden"] - w_state @ self.mean_))
            layer2.weight.copy_(torch.as_tensor(w["w_out"][None, :]))
            layer2.bias.copy_(torch.as_tensor(w["b_out"]))
        return torch.nn.Sequential(layer1, torch.nn.Sigmoid(), layer2, torch.nn.Sigmoid())

    def _get_arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean_, "scale": self.scale_,
                **{f"w.{k}": v for k, v in self.weights_.items()}}

    def _get_extra(self) -> dict[str, Any]:
        return {"loss_curve": list(self.loss_curve_)}

    def _set_arrays(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        self.mean_ = arrays["mean"]
        self.scale_ = arrays["scale"]
        self.weights_ = {k[2:]: v for k, v in arrays.items() if k.startswith("w.")}
        w = self.weights_
        h, d, a = len(w["b_hidden"]), self.n_features_in_, self.n_actions_
        expected = {"w_state": (h, d), "w_action": (h, a), "w_out": (h,), "b_out": (1,)}
        for name, shape in expected.items():
            if w[name].shape != shape:
                raise ValueError(f"weight {name!r} has shape {w[name].shape}, expected {shape}")
        if self.mean_.shape != (d,) or self.scale_.shape != (d,):
            raise ValueError(f"mean/scale have shapes {self.mean_.shape}/{self.scale_.shape}, "
                             f"expected ({d},)")
        self.loss_curve_ = list(extra.get("loss_curve", []))
        self._prepare_inference()
