"""``y += A @ x`` into a preallocated ``y``: the inner loop of value iteration.

scipy's public ``A @ x`` allocates a new vector on every call; at 100,000 states and four
actions that is 3 MB per iteration. scipy's private ``_sparsetools.csr_matvec`` adds into
the caller's buffer. It is used when it exists and passes a self-check against the public
product (once per process); otherwise the public product is used, with the same results.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
import scipy.sparse as sp

_private: Callable[..., None] | Literal[False] | None = None


def _load_private() -> Callable[..., None] | None:
    try:
        from scipy.sparse import _sparsetools  # private: guarded, checked below

        matvec = _sparsetools.csr_matvec
        a = sp.random(7, 5, density=0.5, format="csr", random_state=np.random.default_rng(1))
        x = np.arange(5, dtype=np.float64)
        y = np.full(7, 0.5)
        matvec(7, 5, a.indptr, a.indices, a.data, x, y)
        if not np.array_equal(y, 0.5 + a @ x):
            return None
        return matvec
    except Exception:  # any scipy without it, or with another signature
        return None


def add_matvec(matrix: sp.csr_matrix, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out += matrix @ x`` for a float64 CSR ``matrix`` (m, n), ``x`` (n,), ``out`` (m,)."""
    global _private
    if _private is None:
        _private = _load_private() or False
    if _private:
        _private(matrix.shape[0], matrix.shape[1], matrix.indptr, matrix.indices,
                 matrix.data, x, out)
    else:
        out += matrix @ x
    return out


def uses_private() -> bool:
    """Whether :func:`add_matvec` runs on scipy's private kernel in this process."""
    global _private
    if _private is None:
        _private = _load_private() or False
    return bool(_private)
