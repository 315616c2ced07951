"""How far a float32 evaluation of the MLP may be from the exact risk, from the network.

``MLPPredictor.predict_proba`` evaluates batches in float32 through BLAS, whose summation
order depends on the CPU's kernel, the block size and the thread count, so two runs may
differ by a few float32 ulps of each partial sum. This module bounds the error of that
computation by standard forward-error analysis (Higham, *Accuracy and Stability of
Numerical Algorithms*, 2nd ed., section 3.1: a dot product of k terms in precision u is
within gamma_k = k u / (1 - k u) times the sum of |products|), layer by layer:

    pre = W x + B[a]        (k1 = d + 1 terms, x and W rounded to float32)
    t   = tanh(pre)         (Lipschitz 1; numpy's float32 tanh within 4 ulp)
    z   = w . t             (k2 = hidden terms, w rounded to float32)
    r   = sigmoid(z + c)    (float64; slope r (1 - r) e^|dz| within |dz| of z)

so a tolerance is derived from the weights and the inputs, not chosen by hope.
"""

from __future__ import annotations

import numpy as np

FLOAT32 = 2.0 ** -24  # unit roundoff
FLOAT64 = 2.0 ** -53


def _gamma(k: int, unit: float) -> float:
    return k * unit / (1.0 - k * unit)


def risk_error(predictor, states, actions, unit: float = FLOAT32) -> np.ndarray:
    """A bound on ``|computed risk - exact risk|`` for the network evaluated in the
    precision whose unit roundoff is ``unit`` (``FLOAT32``: ``predict_proba``'s batches;
    ``FLOAT64``: the single-state ``risk``), shape (n,).

    ``predictor`` is a fitted ``MLPPredictor``; ``states`` (n, d) and ``actions`` (n,)
    are what ``predict_proba`` is given. Uses only the public ``weights_``, ``mean_`` and
    ``scale_`` and the network formula of ``MLPPredictor``'s docstring, in the halved
    form the float32 path computes (sigmoid(h) = (1 + tanh(h / 2)) / 2).
    """
    w = predictor.weights_
    states = np.atleast_2d(np.asarray(states, dtype=np.float64))
    actions = np.asarray(actions, dtype=np.intp)
    w_state = w["w_state"] / predictor.scale_  # (hidden, d)
    bias = w["w_action"].T + (w["b_hidden"] - w_state @ predictor.mean_)  # (n_actions, h)
    w_state, bias, w_out = 0.5 * w_state, 0.5 * bias, 0.5 * w["w_out"]
    pre = states @ w_state.T + bias[actions]  # (n, hidden), exact up to float64
    magnitude = np.abs(states) @ np.abs(w_state).T + np.abs(bias[actions])
    d = states.shape[1]
    # inputs and weights rounded to float32 (u each), then the k1-term sum
    tiny = 1e-38  # float32's smallest normal: below it tanh's error is absolute
    d_pre = _gamma(d + 1 + 2, unit) * magnitude
    t = np.tanh(pre)
    d_t = d_pre + 8.0 * unit * np.abs(t) + tiny
    abs_w = np.abs(w_out) * (1.0 + unit)
    d_z = d_t @ abs_w + _gamma(len(w_out) + 1, unit) * ((np.abs(t) + d_t) @ abs_w)
    z = t @ w_out
    d_z += unit * (np.abs(z) + d_z)  # the logit's own rounding
    computed = predictor.predict_proba(states, actions)  # for the slope r (1 - r) only
    # the true slope: within |r - computed| <= d_z / 4 of computed's, times e^|dz| over
    # the interval (sigmoid'(z + e) <= sigmoid'(z) e^|e|)
    slope = (computed * (1.0 - computed) + 0.25 * d_z) * np.exp(d_z)
    return np.minimum(slope * d_z + 4.0 * FLOAT64, 1.0)  # + float64's expit
