"""The paper's contextual-affordance network: a one-hidden-layer MLP.

Training runs in torch (seeded, deterministic, single-threaded). Prediction does not use
torch: the weights are copied to float64 numpy arrays at the end of ``fit``, because
torch's per-call overhead (about 20 µs for one 4-190-1 pass on the development machine)
would dominate a per-step shield.

Two inference paths (see ``python -m tests.benchmarks.report`` in the checkout):

- one state, every action (``risk``, the shield's per-step query): float64, by a numba
  kernel (``shieldkit.predictors._mlp_kernel``, about 2 µs for the 4 actions of a
  4-190-1 network) loaded at the first such query, never at import: that query pays
  about 1.5 s to compile, 0.4 s from numba's disk cache, numba's import included (2 to
  2.5 times that on a busy machine; :func:`inference_kernel` pays it ahead). Without
  numba, ``SHIELDKIT_NO_NUMBA=1`` or ``set_inference_kernel("numpy")``: six numpy calls,
  about 5.5 µs;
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

import os
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import torch

from shieldkit._lazy import expit
from shieldkit._threads import blas_single_thread, torch_threads
from shieldkit._validation import check_choice, check_int, check_positive_float
from shieldkit.errors import InvalidInputError
from shieldkit.predictors.base import EffectPredictor

_OPTIMIZERS = ("adam", "sgd")
# Rows per block of the batched pass. A (512, d + n_actions) x (d + n_actions, 190)
# float32 product takes OpenBLAS's small-matrix path (same time with 1 and 2 threads,
# measured); at 1024 rows it switches to the threaded kernel. 512 x 190 float32 is 390 KB.
_BLOCK_ROWS = 512
# From this many rows on, also limit BLAS to one thread for the call (costs ~15 µs).
_BLAS_LIMIT_ROWS = 8 * _BLOCK_ROWS

#: Set to 1 to keep the single-state path on numpy (read at the first single-state query).
NO_NUMBA_ENV = "SHIELDKIT_NO_NUMBA"
_kernel: Any = None  # None: not chosen yet; False: numpy; else the compiled kernel


def set_inference_kernel(name: str) -> str:
    """Choose the single-state path of every :class:`MLPPredictor` in the process.

    ``name``: "auto" (numba if installed and :data:`NO_NUMBA_ENV` is unset, chosen at the
    next query), "numba" (load it now, or raise ``ImportError``) or "numpy". Returns the
    path chosen: "numba", "numpy", or "auto" until the next query.
    """
    global _kernel
    check_choice(name, "name", ("auto", "numba", "numpy"))
    _kernel = None if name == "auto" else False
    if name == "numba":
        _kernel = _load_kernel(required=True)
    return "auto" if _kernel is None else inference_kernel()


def inference_kernel() -> str:
    """The single-state path in use, "numba" or "numpy", choosing it now if no query has
    yet (so a caller can pay numba's import and compile before a timed loop)."""
    return "numba" if _resolve_kernel() else "numpy"


def _resolve_kernel() -> Any:
    global _kernel
    if _kernel is None:
        _kernel = (False if os.environ.get(NO_NUMBA_ENV, "") not in ("", "0")
                   else _load_kernel(required=False))
    return _kernel


def _load_kernel(required: bool) -> Any:
    """The compiled kernel, checked against the numpy formula, or False."""
    try:
        from shieldkit.predictors import _mlp_kernel
    except ImportError as exc:  # numba is not installed
        if required:
            raise ImportError(f"the numba kernel needs numba (pip install numba): {exc}"
                              ) from exc
        return False
    except Exception as exc:  # numba cannot compile it (another version?): numpy answers
        message = f"the numba MLP kernel does not compile ({exc!r}): using numpy"
    else:  # a miscompiled kernel (another CPU, another LLVM) must not answer for numpy
        rng = np.random.default_rng(0)
        w_state, bias, w_out, state = (rng.normal(size=s) for s in ((5, 3), (2, 5), 5, 3))
        got = _mlp_kernel.risk(_pack(w_state, bias, w_out, 0.5), state)
        expected = expit(w_out @ expit(w_state @ state + bias).T + 0.5)
        if np.allclose(got, expected, rtol=0.0, atol=1e-12):
            return _mlp_kernel.risk
        message = f"the numba MLP kernel gives {got}, numpy {expected}: using numpy"
    if required:
        raise ImportError(message)
    warnings.warn(message, RuntimeWarning, stacklevel=3)
    return False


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
        (w1, b1, w2, b2), self.loss_curve_ = _train(
            inputs, unsafe, hidden, self.optimizer == "adam", lr, epochs, batch, seed)
        d = states.shape[1]
        self.weights_ = {"w_state": np.ascontiguousarray(w1[:, :d]),
                         "w_action": np.ascontiguousarray(w1[:, d:]),
                         "b_hidden": b1, "w_out": w2[0].copy(), "b_out": b2}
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
        # The compiled kernel's copy, unhalved (it evaluates the sigmoids directly).
        self._packed = _pack(w_state, w["w_action"].T + b_hidden, w["w_out"],
                             float(w["b_out"][0]))
        # Batches, float32: input [x, one-hot a] (n, d + n_actions) times
        # [W_s'^T ; B'] (d + n_actions, hidden); the output bias is added in float64.
        self._w_in32 = np.ascontiguousarray(np.vstack([self._w_state.T, self._action_bias]),
                                            dtype=np.float32)
        self._w_out32 = self._w_out.astype(np.float32)
        self._one_hot32 = np.eye(self.n_actions_, dtype=np.float32)

    # ----------------------------------------------------------------- inference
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
        kernel = _kernel if _kernel is not None else _resolve_kernel()
        if kernel:
            try:
                return kernel(self._packed, state)
            except TypeError:  # not a float64 vector: numba's signature refuses it
                pass
        return self._risk_numpy(state)

    def _risk_numpy(self, state: np.ndarray) -> np.ndarray:
        hidden = self._action_bias + np.dot(self._w_state, state)  # (n_actions, hidden)
        np.tanh(hidden, out=hidden)
        out = np.dot(hidden, self._w_out)
        out += self._b_out
        return expit(out, out=out)

    def risk_unchecked(self, state: np.ndarray) -> np.ndarray:
        # As the base class with ``_risk`` inlined (a call is 5 % of 2 µs), known-unsafe in place
        kernel = _kernel
        if kernel:
            try:
                risk = kernel(self._packed, state)
            except TypeError:
                risk = self._risk_numpy(state)
        else:  # numpy, or (None) the first query, which chooses the path
            risk = self._risk_numpy(state) if kernel is False else self._risk(state)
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

    def risk_bounds(self, low: Any, high: Any) -> tuple[np.ndarray, np.ndarray]:
        """Sound bounds of the network's risk over a box of states.

        Interval bound propagation through the standardisation, the sigmoid hidden layer
        and the sigmoid output (both monotone): for every state ``s`` with
        ``low <= s <= high`` (element-wise) and every action ``a``, the network's risk
        lies in ``[lower[a], upper[a]]``, up to floating-point rounding (about 1e-12
        here; the float32 batch path adds up to about 1e-6, so compare with a margin).
        The known-unsafe hard constraint only ever raises a risk (to 1.0), so ``lower``
        bounds the predictor's full answer too; ``upper`` bounds the network only.

        Parameters
        ----------
        low, high : array-like of shape (n_features,)
            The box in raw state features; ``low`` may hold -inf, ``high`` inf.

        Returns
        -------
        lower, upper : ndarray of shape (n_actions,), float64 in [0, 1]
        """
        self._check_fitted()
        low, high = self._check_box(low, high)
        w = self.weights_
        z_low, z_high = (low - self.mean_) / self.scale_, (high - self.mean_) / self.scale_
        with np.errstate(invalid="ignore", over="ignore"):
            at_low, at_high = w["w_state"] * z_low, w["w_state"] * z_high  # (hidden, d)
            at_low[w["w_state"] == 0] = at_high[w["w_state"] == 0] = 0.0  # not 0 * inf
            pre_low = np.minimum(at_low, at_high).sum(axis=1) + w["b_hidden"]
            pre_high = np.maximum(at_low, at_high).sum(axis=1) + w["b_hidden"]
        # inf - inf (a bound near 1e300 overflowing a product): widen, stay sound
        pre_low[np.isnan(pre_low)], pre_high[np.isnan(pre_high)] = -np.inf, np.inf
        action = w["w_action"].T  # (n_actions, hidden)
        h_low, h_high = expit(pre_low + action), expit(pre_high + action)
        w_out, b_out = w["w_out"], float(w["b_out"][0])
        pos, neg = np.maximum(w_out, 0.0), np.minimum(w_out, 0.0)
        return (expit(h_low @ pos + h_high @ neg + b_out),
                expit(h_high @ pos + h_low @ neg + b_out))

    def _check_box(self, low: Any, high: Any) -> tuple[np.ndarray, np.ndarray]:
        d, box = self.n_features_in_, []
        for name, bound, excluded in (("low", low, np.inf), ("high", high, -np.inf)):
            try:
                array = np.asarray(bound, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(f"{name} must be array-like of {d} numbers; could "
                                        f"not convert {type(bound).__name__}: {exc}") from None
            if array.shape != (d,):
                raise InvalidInputError(f"{name} has shape {array.shape}, expected ({d},)")
            bad = np.flatnonzero(np.isnan(array) | (array == excluded))  # or no state
            if len(bad):
                raise InvalidInputError(f"{name}[{bad[0]}] == {float(array[bad[0]])!r}, must "
                                        f"be a number or {-excluded!r}")
            box.append(array)
        below = np.flatnonzero(~(box[0] <= box[1]))
        if len(below):
            i = below[0]
            raise InvalidInputError(f"high[{i}] == {float(box[1][i])!r}, must be >= low[{i}] "
                                    f"== {float(box[0][i])!r}")
        return box[0], box[1]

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

    # ----------------------------------------------------------------- persistence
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


# ----------------------------------------------------------------- training
def _train(inputs: np.ndarray, unsafe: np.ndarray, hidden: int, adam: bool, lr: float,
           epochs: int, batch: int, seed: int) -> tuple[list[np.ndarray], list[float]]:
    """Fit on ``inputs`` (n, k); return the float64 weights w1 (hidden, k), b1 (hidden,),
    w2 (1, hidden), b2 (1,) and the loss per epoch. The arithmetic of shieldkit 0.1's
    ``nn.Sequential``/``BCEWithLogitsLoss``/``torch.optim`` loop (bit-identical, tested)
    with less work per step: functional forward, ``autograd.grad`` (no ``zero_grad``), no
    full-batch copy, the losses read once at the end, the optimizer written out."""
    import torch  # here: prediction, and processes that only predict, need no torch
    from torch.nn import functional

    generator = torch.Generator().manual_seed(seed)
    n = len(inputs)
    with torch_threads(1):
        x = torch.as_tensor(inputs, dtype=torch.float32)
        y = torch.as_tensor(unsafe, dtype=torch.float32)
        params = []  # drawn from our generator (not torch's), in nn.Linear's order and bounds
        for fan_in, fan_out in ((inputs.shape[1], hidden), (hidden, 1)):
            bound = 1.0 / np.sqrt(fan_in)
            for shape in ((fan_out, fan_in), (fan_out,)):
                tensor = torch.empty(shape).uniform_(-bound, bound, generator=generator)
                params.append(tensor.requires_grad_())
        w1, b1, w2, b2 = params
        update = _Adam(params, lr) if adam else _SGD(params, lr)
        steps = []  # (loss tensor, rows) per step, read once at the end
        for _ in range(epochs):
            order = torch.randperm(n, generator=generator) if batch < n else None
            for start in range(0, n, batch):  # once when full-batch
                idx = None if order is None else order[start:start + batch]
                xb, yb = (x, y) if idx is None else (x[idx], y[idx])
                logits = functional.linear(torch.sigmoid(functional.linear(xb, w1, b1)),
                                           w2, b2)
                loss = functional.binary_cross_entropy_with_logits(logits.squeeze(1), yb)
                update.step(torch.autograd.grad(loss, params))
                steps.append((loss.detach(), n if idx is None else len(idx)))
        values = torch.stack([loss for loss, _ in steps]).tolist()
    curve, per_epoch = [], len(steps) // epochs
    for epoch in range(epochs):  # the per-step version's float64 arithmetic, in order
        total = 0.0
        for k in range(epoch * per_epoch, (epoch + 1) * per_epoch):
            total += values[k] * steps[k][1]
        curve.append(total / n)
    return [p.detach().double().numpy() for p in params], curve


class _Adam:
    """``torch.optim.Adam(params, lr)`` with its defaults (betas 0.9, 0.999, eps 1e-8),
    op for op as its single-tensor update, the one it runs on CPU: bit-identical (tested).

    Why not torch.optim.Adam: constructing a torch optimizer imports ``torch._dynamo``,
    about 1 s (more than the reproduction's three fits), and its step costs 120 to 160 µs
    for 4 tensors, this one about 65 µs (measured on the development machine).
    """

    def __init__(self, params: list[torch.Tensor], lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        import torch

        self.params, self.lr, self.betas, self.eps = params, lr, betas, eps
        self.no_grad = torch.no_grad
        self.exp_avg = [torch.zeros_like(p) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in params]
        # torch counts steps in a float32 tensor; so do we (exact up to 2**24 steps)
        self.count = np.float32(0.0)

    def step(self, grads: tuple[torch.Tensor, ...]) -> None:
        beta1, beta2 = self.betas
        self.count = np.float32(self.count + np.float32(1.0))
        step = float(self.count)
        step_size = self.lr / (1 - beta1**step)
        bias_correction2_sqrt = (1 - beta2**step) ** 0.5
        with self.no_grad():
            for param, grad, exp_avg, exp_avg_sq in zip(self.params, grads, self.exp_avg,
                                                        self.exp_avg_sq, strict=True):
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(self.eps)
                param.addcdiv_(exp_avg, denom, value=-step_size)


class _SGD:
    """``torch.optim.SGD(params, lr)``'s update (no momentum, no weight decay)."""

    def __init__(self, params: list[torch.Tensor], lr: float):
        import torch

        self.params, self.lr, self.no_grad = params, lr, torch.no_grad

    def step(self, grads: tuple[torch.Tensor, ...]) -> None:
        with self.no_grad():
            for param, grad in zip(self.params, grads, strict=True):
                param.add_(grad, alpha=-self.lr)


# |exponent| bound of the kernel's factored path: exp(+-700), 2**+-1010 are normal doubles
_KERNEL_LIMIT = 700.0


def _pack(w_state: np.ndarray, bias: np.ndarray, w_out: np.ndarray,
          b_out: float) -> np.ndarray:
    """The network ``risk[a] = sigmoid(w_out . sigmoid(w_state @ x + bias[a]) + b_out)``
    (``w_state`` (hidden, d), ``bias`` (n_actions, hidden), ``w_out`` (hidden,)) as the
    one array the compiled kernel reads (numba's dispatch costs about 0.1 µs per array
    argument), built with numpy only.

    Returns a C-contiguous float64 array of shape (d + 2 * n_actions + 3,
    max(hidden, 3)), rows: ``-w_state.T`` (d), ``exp(-bias)`` (n_actions), ``bias``
    (n_actions), ``w_out``, the exponent bound per unit (``_KERNEL_LIMIT``, or -1 for a
    unit some action's bias puts out of range: computed directly), ``[b_out, d,
    n_actions]``. Units past ``hidden`` are zero and contribute exactly 0.
    """
    (hidden, d), k = w_state.shape, bias.shape[0]
    params = np.zeros((d + 2 * k + 3, max(hidden, 3)))
    params[:d, :hidden] = -w_state.T
    params[d + k:d + 2 * k, :hidden] = bias
    in_range = np.all(np.abs(params[d + k:d + 2 * k]) <= _KERNEL_LIMIT, axis=0)  # not NaN
    # A unit out of range never reads its factor: exp(-0) = 1 keeps the array finite.
    params[d:d + k] = np.exp(-np.where(in_range, params[d + k:d + 2 * k], 0.0))
    params[d + 2 * k, :hidden] = w_out
    params[d + 2 * k + 1] = np.where(in_range, _KERNEL_LIMIT, -1.0)
    params[d + 2 * k + 2, :3] = b_out, d, k
    return params
