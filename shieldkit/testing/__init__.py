"""Hypothesis strategies and ready-made safety checks for your own test suite.

Requires Hypothesis (``pip install 'shieldkit[test]'``).

Strategies
----------
- :func:`states` -- observations of a Gymnasium space (``Discrete``, ``Box``) or of
  your own bounds ``(low, high)``;
- :func:`actions` -- action indices;
- :func:`transitions` -- labelled transitions ``(state, action, unsafe)``, drawn from a
  finite dataset or labelled by a safety model.

Checks (plain functions: they raise ``AssertionError`` naming every offending pair)
------------------------------------------------------------------------------------
- :func:`assert_never_permits` -- none of the given (state, action) pairs is permitted;
- :func:`assert_matches_oracle` -- in each state the shield permits exactly the actions
  the oracle says are safe.

Property factories (the same checks under Hypothesis, so a failure is shrunk to a
minimal counterexample)
----------------------------------------------------------------------------------
- :func:`check_never_permits`, :func:`check_matches_oracle`.

The predictor contract (scikit-learn's ``check_estimator`` idiom)
------------------------------------------------------------------
- :func:`check_predictor` runs shieldkit's own contract checks on your backend;
  :func:`parametrize_with_checks` turns them into one pytest test per check.

Examples
--------
A user's predictor, trained on their data, must never permit what the data says is
unsafe:

>>> import numpy as np
>>> from shieldkit import LookupTablePredictor, Shield
>>> from shieldkit.testing import assert_never_permits, check_never_permits, unsafe_pairs
>>> states = np.array([[0.0], [0.0], [1.0], [2.0]])
>>> acts = np.array([0, 1, 1, 0])
>>> unsafe = np.array([True, False, True, False])
>>> shield = Shield(LookupTablePredictor(n_actions=2).fit(states, acts, unsafe))
>>> pairs = unsafe_pairs(states, acts, unsafe)
>>> assert_never_permits(shield, pairs)     # exhaustive over a finite list
>>> check_never_permits(shield, pairs)      # the same under Hypothesis (shrinks)

See ``examples/test_my_predictor.py`` for a complete suite.
"""

try:
    import hypothesis  # noqa: F401
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError("shieldkit.testing needs Hypothesis: pip install 'shieldkit[test]' "
                      "(or pip install hypothesis)") from exc

from shieldkit.testing.checks import (
    assert_matches_oracle,
    assert_never_permits,
    check_matches_oracle,
    check_never_permits,
)
from shieldkit.testing.contract import check_predictor, parametrize_with_checks
from shieldkit.testing.strategies import (
    LabelledTransition,
    actions,
    states,
    transitions,
    unsafe_pairs,
)

__all__ = [
    "LabelledTransition",
    "actions",
    "assert_matches_oracle",
    "assert_never_permits",
    "check_matches_oracle",
    "check_never_permits",
    "check_predictor",
    "parametrize_with_checks",
    "states",
    "transitions",
    "unsafe_pairs",
]
