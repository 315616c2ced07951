"""Ready-made safety checks (plain assertions) and their Hypothesis property forms."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from hypothesis.strategies import SearchStrategy

from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield
from shieldkit.testing.strategies import LabelledTransition
from shieldkit.verification.verify import verify

__all__ = ["assert_matches_oracle", "assert_never_permits", "check_matches_oracle",
           "check_never_permits"]


def _show(state: Any) -> str:
    if isinstance(state, np.ndarray):
        return repr(state.tolist())
    return repr(state)


def assert_never_permits(shield: Shield, pairs: Iterable[tuple[Any, int]], *,
                         max_listed: int = 10) -> None:
    """Assert that ``shield`` permits none of the (state, action) pairs.

    Parameters
    ----------
    shield : Shield
    pairs : iterable of (state, action)
        For example :func:`unsafe_pairs` of the shield's training data. A
        :class:`LabelledTransition` is checked only if it is labelled unsafe.
    max_listed : int
        How many offending pairs the message lists (it always gives the count).

    Raises
    ------
    AssertionError
        Naming each offending (state, action) with its risk and the threshold.

    Examples
    --------
    >>> import numpy as np
    >>> from shieldkit import LookupTablePredictor, Shield
    >>> p = LookupTablePredictor(n_actions=2).fit([[0.0], [0.0]], [0, 1], [True, False])
    >>> assert_never_permits(Shield(p), [(np.array([0.0]), 0)])
    >>> assert_never_permits(Shield(p), [(np.array([0.0]), 1)])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    AssertionError: the shield permits 1 of 1 (state, action) pairs it must block ...
    """
    offending, n = [], 0
    for pair in pairs:
        if isinstance(pair, LabelledTransition):
            if not pair.unsafe:
                continue
            state, action = pair.state, pair.action
        else:
            state, action = pair
        n += 1
        mask = shield.action_mask(state)
        if mask[int(action)]:
            offending.append((state, int(action), float(shield.risk(state)[int(action)])))
    if offending:
        lines = [f"the shield permits {len(offending)} of {n} (state, action) pairs it must "
                 f"block (threshold {shield.threshold}):"]
        lines += [f"  state {_show(s)} action {a}: risk {r!r}"
                  for s, a, r in offending[:max_listed]]
        if len(offending) > max_listed:
            lines.append(f"  ... and {len(offending) - max_listed} more")
        raise AssertionError("\n".join(lines))


def assert_matches_oracle(shield: Shield, oracle: Any, states: Iterable[Any], *,
                          actions: Any = None, max_listed: int = 10) -> None:
    """Assert that in every state the shield permits exactly the actions the oracle says
    are safe (no false permit and no false block).

    Parameters
    ----------
    shield : Shield
    oracle : Shield, SafetyModel or callable
        See :func:`shieldkit.verification.as_oracle`: an oracle shield (its permitted mask is the
        truth), a model with ``unsafe_actions(state)``, or ``state -> unsafe mask``.
    states : iterable of observations
    actions : optional
        Which actions to compare, as in :func:`shieldkit.verification.verify`.

    Raises
    ------
    AssertionError
        Listing the states with false permits and false blocks.

    Examples
    --------
    >>> from shieldkit import OraclePredictor, Shield
    >>> from shieldkit.envs import CliffWalkingModel, GridFeatures
    >>> model = CliffWalkingModel(12, 4)
    >>> shield = Shield(OraclePredictor(model), features=GridFeatures(12, 4, "index"))
    >>> assert_matches_oracle(shield, model, range(48))
    """
    report = verify(shield, oracle, states, actions=actions)
    if report.exact:
        return
    lines = [f"the shield differs from the oracle: {report.false_permits} false permits, "
             f"{report.false_blocks} false blocks over {report.n_states} states"]
    for error in report.errors[:max_listed]:
        lines.append(f"  state {error.state!r}: permitted {error.permitted}, oracle unsafe "
                     f"{error.unsafe}, false permits {error.false_permits}, false blocks "
                     f"{error.false_blocks}")
    if len(report.errors) > max_listed:
        lines.append(f"  ... and {len(report.errors) - max_listed} more states")
    raise AssertionError("\n".join(lines))


# --------------------------------------------------------------------------- properties
def _settings(settings: hypothesis_settings | None) -> hypothesis_settings:
    # A shield call is fast, but the first call of a predictor can be slow (imports,
    # caches): Hypothesis's deadline would make such a run flaky, not wrong.
    base = hypothesis_settings() if settings is None else settings
    return hypothesis_settings(base, deadline=None,
                               suppress_health_check=[*base.suppress_health_check,
                                                      HealthCheck.too_slow])


def check_never_permits(shield: Shield, pairs: Sequence[tuple[Any, int]], *,
                        settings: hypothesis_settings | None = None) -> None:
    """Run :func:`assert_never_permits` under Hypothesis, one pair per example.

    Hypothesis draws pairs with ``sampled_from(pairs)``; a failure is reported as the
    *first* offending pair of the list (it shrinks towards the start), with Hypothesis's
    failing example. Use this for a large or changing list; use
    :func:`assert_never_permits` to check a finite list exhaustively.

    Parameters
    ----------
    shield : Shield
    pairs : sequence of (state, action)
    settings : hypothesis.settings or None
        For example ``settings(max_examples=500)``; None uses the active profile
        (``deadline`` is always disabled and the ``too_slow`` health check suppressed:
        predictor latency is not what is being tested).

    Raises
    ------
    AssertionError
        From the shrunk counterexample.
    """
    pairs = list(pairs)
    if not pairs:
        raise InvalidInputError("pairs is empty: nothing to check")

    @_settings(settings)
    @given(st.sampled_from(pairs))
    def never_permits(pair: tuple[Any, int]) -> None:
        assert_never_permits(shield, [pair])

    never_permits()


def check_matches_oracle(shield: Shield, oracle: Any, state_strategy: SearchStrategy[Any], *,
                         settings: hypothesis_settings | None = None) -> None:
    """Run :func:`assert_matches_oracle` under Hypothesis over ``state_strategy``.

    Each example is one state; Hypothesis shrinks a failing state towards the simplest
    one (for example a cell index towards 0, a float towards 0.0).

    Parameters
    ----------
    shield : Shield
    oracle : Shield, SafetyModel or callable
    state_strategy : SearchStrategy
        For example ``states(env.observation_space)``.
    settings : hypothesis.settings or None
        As in :func:`check_never_permits`.
    """
    @_settings(settings)
    @given(state_strategy)
    def matches_oracle(state: Any) -> None:
        assert_matches_oracle(shield, oracle, [state])

    matches_oracle()
