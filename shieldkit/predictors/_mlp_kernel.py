"""The compiled single-state forward pass of :class:`~shieldkit.MLPPredictor` (numba).

Optional: this module imports numba, and :mod:`shieldkit.predictors.mlp` imports it only
at the first single-state query (never at ``import shieldkit``), falling back to its numpy
path when numba is missing or ``SHIELDKIT_NO_NUMBA=1`` is set.

Why a kernel: the shield asks for the risk of every action of one state on every step.
numpy's six calls for a 4-190-1 network cost about 5.5 µs, almost all per-call overhead;
a numba kernel evaluating tanh or exp for each of the 4 x 190 hidden units is hardly
faster (scalar libm calls, about 4 to 8 µs). This one takes about 1.7 to 1.9 µs, call
included (4-190-1 network, 4 actions, the 2-core development machine), because:

- the hidden pre-activation of action ``a`` is ``z[a, j] = (W x)[j] + B[a, j]``, so
  ``exp(-z[a, j]) = exp(g[j]) * C[a, j]`` with ``g = -W x`` and ``C = exp(-B)`` computed
  once per network: 190 exponentials per query instead of 760, and the rest is
  multiply-add-divide loops that LLVM vectorises;
- the 190 exponentials are evaluated by a branch-free polynomial (below) that vectorises
  too, where ``math.exp`` is a scalar call;
- the network arrives packed in one array (``shieldkit.predictors.mlp._pack``, built
  with numpy at fit or load): numba's dispatch costs about 0.1 µs per array argument;
- "reassoc" (vectorised sums) and the "numpy" error model (no zero-division branch
  around each division) are worth about 0.5 µs and 0.4 µs.

Accuracy: within 1e-12 of the numpy path (tested over random networks, states and
extreme weights). The factored form needs both factors to be normal doubles, so a hidden
unit with ``|g[j]| > 700`` or ``|B[a, j]| > 700`` for some action is computed directly,
``1 / (1 + exp(g[j] - B[a, j]))``, which overflows to the right limit (0) and never
meets ``inf * 0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import numba
import numpy as np

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher

_F = TypeVar("_F", bound=Callable[..., object])

# Cody-Waite split of ln 2 (fdlibm's constants): n * _LN2_HI is exact for |n| < 2**11.
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
# Taylor coefficients 1 / k! for k = 3..13: on |r| <= ln(2) / 2 the truncation error is
# below 1e-17 relative, so the result is within about 1 ulp of math.exp (tested).
_C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10, _C11, _C12, _C13 = (
    1.0 / math.factorial(k) for k in range(3, 14))

# "numpy" error model: a float division by zero gives inf instead of raising, so there is
# no check whose branch keeps LLVM from vectorising the divisions (none here can see a
# zero denominator anyway).
_KERNEL_OPTIONS: dict[str, Any] = {"nogil": True, "boundscheck": False, "error_model": "numpy"}


def _jit(signature: str, fastmath: set[str]) -> Callable[[_F], Dispatcher[_F]]:
    """``numba.njit`` compiling ``signature`` at once (at this module's import, the first
    single-state query), cached on disk when numba finds a writable cache directory:
    measured on the 2-core machine, 1.4 s to compile, 0.24 s to load from the cache, plus
    0.14 s to import numba (2 to 2.5 times that while the machine was busy)."""
    def decorate(function: _F) -> Dispatcher[_F]:
        try:
            return numba.njit(signature, cache=True, fastmath=fastmath,
                              **_KERNEL_OPTIONS)(function)
        except RuntimeError:  # no writable cache location for numba: compile in memory
            return numba.njit(signature, cache=False, fastmath=fastmath,
                              **_KERNEL_OPTIONS)(function)
    return decorate


# Only "contract" (fused multiply-add): reassociation could fold the two-constant range
# reduction back into one product and lose the precision the split buys.
@_jit("void(float64[::1], float64[::1], float64[::1], int64[::1])", {"contract"})
def _exp_limited(g: np.ndarray, limit: np.ndarray, out: np.ndarray,
                 scratch: np.ndarray) -> None:
    """``out[j] = exp(g[j])`` where ``|g[j]| <= limit[j]`` (else ``out[j] = 1``).

    ``exp(x) = 2**n * exp(r)`` with ``n = round(x / ln 2)``, ``|r| <= ln(2) / 2``; the
    power of two is written into the exponent bits (``scratch``, int64 of shape (h,)).
    """
    for j in range(g.shape[0]):
        x = g[j] if abs(g[j]) <= limit[j] else 0.0  # NaN fails the test, too
        n = math.floor(x * _INV_LN2 + 0.5)
        r = (x - n * _LN2_HI) - n * _LN2_LO
        out[j] = 1.0 + r * (1.0 + r * (0.5 + r * (_C3 + r * (_C4 + r * (_C5 + r * (
            _C6 + r * (_C7 + r * (_C8 + r * (_C9 + r * (_C10 + r * (_C11 + r * (
                _C12 + r * _C13))))))))))))
        scratch[j] = (np.int64(n) + 1023) << 52
    scale = scratch.view(np.float64)
    for j in range(g.shape[0]):
        out[j] *= scale[j]


# "reassoc" lets LLVM vectorise the sums over hidden units (a different, equally exact
# summation order); no "nnan"/"ninf": the overflow handling relies on IEEE inf.
@_jit("float64[::1](float64[:, ::1], float64[:])", {"reassoc", "contract"})
def risk(params: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The network's risk of every action in one state.

    Parameters
    ----------
    params : ndarray of shape (d + 2 * n_actions + 3, width), float64
        The network as ``shieldkit.predictors.mlp._pack`` lays it out: rows ``-W.T``
        (d), ``C = exp(-B)`` (n_actions), ``B`` (n_actions), ``w_out``, the per-unit
        bound of the factored path, and ``[b_out, d, n_actions]``.
    state : ndarray of shape (d,), float64
        Raw (not standardised) state features.

    Returns
    -------
    ndarray of shape (n_actions,), float64 in [0, 1]: a fresh array.
    """
    meta = params.shape[0] - 1
    d, n_actions = int(params[meta, 1]), int(params[meta, 2])
    if state.shape[0] != d:  # the rows below are found from d: never read past them
        raise ValueError("state has another number of features than the network")
    hidden = params.shape[1]
    w_out, limit, b_out = params[meta - 2], params[meta - 1], params[meta, 0]
    work = np.empty(4 * hidden)  # one allocation for the scratch vectors (~40 ns each)
    g, e, w_fast = work[:hidden], work[hidden:2 * hidden], work[2 * hidden:3 * hidden]
    g[:] = 0.0
    for i in range(d):
        xi = state[i]
        row = params[i]
        for j in range(hidden):
            g[j] += row[j] * xi
    _exp_limited(g, limit, e, work[3 * hidden:].view(np.int64))
    n_direct = 0  # w_fast: w_out on the factored units, 0 on the direct ones
    for j in range(hidden):
        fast = abs(g[j]) <= limit[j]  # False for NaN: computed directly, gives NaN
        w_fast[j] = w_out[j] if fast else 0.0
        n_direct += 0 if fast else 1
    out = np.empty(n_actions)
    for a in range(n_actions):
        c = params[d + a]
        total = 0.0
        for j in range(hidden):
            total += w_fast[j] / (1.0 + e[j] * c[j])
        if n_direct:
            b = params[d + n_actions + a]
            for j in range(hidden):
                if not abs(g[j]) <= limit[j]:
                    total += w_out[j] / (1.0 + math.exp(g[j] - b[j]))
        out[a] = 1.0 / (1.0 + math.exp(-(total + b_out)))
    return out
