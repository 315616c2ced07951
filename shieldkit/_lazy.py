"""Heavy functions imported at first use.

``scipy.special`` costs about 0.15 s to import; a process that only answers from
precomputed tables (a reproduction's worker) never calls it, so it is not loaded there.
"""

from __future__ import annotations

from typing import Any

_expit: Any = None


def expit(x: Any, out: Any = None) -> Any:
    """``scipy.special.expit`` (the logistic function), loading scipy at the first call."""
    global _expit
    if _expit is None:
        from scipy.special import expit as scipy_expit

        _expit = scipy_expit
    return _expit(x) if out is None else _expit(x, out=out)
