"""Two more properties of :mod:`shieldkit.formal`, exact, on small drawn MDPs
(``properties/_mdps.py``, as in ``test_formal_properties``):

(a) *The unbounded analysis is an upper bound*: ``analyse(mdp, None, tol=...)`` reports,
    for every (state, action), a risk at least the true least probability of ever
    failing and at most ``tol`` above it; its lower bound is below the truth, its gap at
    most ``tol``; a ``delta_shield`` with ``horizon=None`` permits no action whose true
    risk exceeds delta. The truth is computed here in rational arithmetic: the least, over
    every memoryless deterministic policy, of the policy's probability of reaching FAIL
    (a linear system solved exactly, after the states that cannot reach FAIL under the
    policy are set to 0), which is the optimum for a minimal reachability probability.
(b) *A delta-shield permits a risk exactly at delta* (``<=``, not ``<``): on MDPs whose
    probabilities are multiples of 1/4, every risk within H <= 5 steps is a dyadic
    rational, computed by the library without rounding; the shield's risk equals the
    exact one bit for bit and an action is permitted iff its exact risk is ``<= delta``,
    with ``delta`` drawn among those risks (and pinned in ``@example``).

Planted defects at the end: an analysis that returns its lower bound (an iteration
stopped early from below), and a delta shield that compares with ``<``.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from fractions import Fraction
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

import shieldkit.formal.analysis as analysis_module
from properties._helpers import FAILS, no_shrink_settings, plant, record
from properties._mdps import Spec, exact_risk, specs
from shieldkit import Shield
from shieldkit.formal import FiniteMDP, SafetyAnalysis, delta_shield

#: The library's own analysis, kept for the planted defect (which wraps it).
ANALYSE = analysis_module.analyse


# --------------------------------------------------------------------------- (a) upper
def _solve(matrix: list[list[Fraction]], rhs: list[Fraction]) -> list[Fraction]:
    """Gaussian elimination in exact arithmetic (the matrix is nonsingular)."""
    n = len(rhs)
    rows = [[*matrix[i], rhs[i]] for i in range(n)]
    for col in range(n):
        pivot = next(r for r in range(col, n) if rows[r][col] != 0)
        rows[col], rows[pivot] = rows[pivot], rows[col]
        for r in range(n):
            if r != col and rows[r][col] != 0:
                factor = rows[r][col] / rows[col][col]
                rows[r] = [x - factor * y for x, y in zip(rows[r], rows[col], strict=True)]
    return [rows[i][n] / rows[i][i] for i in range(n)]


def policy_value(spec: Spec, policy: dict[int, int]) -> list[Fraction]:
    """P(reach FAIL) from every state under ``policy`` (state -> action), exactly."""
    n = spec.n
    out = {s: dict(spec.outcomes(s, a)) for s, a in policy.items()}
    reach = {s for s in policy if out[s].get(n, 0) > 0}
    grown = True
    while grown:  # the states from which FAIL is reachable under the policy
        new = {s for s in policy if s not in reach and any(c in reach for c in out[s])}
        reach |= new
        grown = bool(new)
    order = sorted(reach)
    matrix = [[Fraction(int(i == j)) - out[i].get(j, Fraction(0)) for j in order]
              for i in order]
    solved = _solve(matrix, [out[i].get(n, Fraction(0)) for i in order]) if order else []
    value = [Fraction(0)] * n
    for s, x in zip(order, solved, strict=True):
        value[s] = x
    return value


def exact_unbounded(spec: Spec) -> list[list[Fraction]]:
    """q(s, a) = P(FAIL | s, a) + sum P(s' | s, a) v(s'), v the least over the policies;
    1 in an unsafe state and for an action without outcomes."""
    n, k = spec.n, spec.k
    safe = [s for s in range(n) if not spec.unsafe[s]]
    choices = [[a for a in range(k) if spec.usable(s, a)] for s in safe]
    v = [Fraction(1)] * n
    for picked in itertools.product(*choices):
        value = policy_value(spec, dict(zip(safe, picked, strict=True)))
        v = [min(old, new) if s in safe else old for s, (old, new) in
             enumerate(zip(v, value, strict=True))]
    q = [[Fraction(1)] * k for _ in range(n)]
    for s in safe:
        for a in range(k):
            if spec.rows[s * k + a]:
                q[s][a] = sum((p if col == n else Fraction(0) if col == n + 1 else p * v[col]
                               for col, p in spec.outcomes(s, a)), Fraction(0))
    return q


SLACK = 1e-12


def unbounded_is_an_upper_bound(**given_settings: Any) -> Callable[[], None]:
    """The property (a), for ``shieldkit.formal.analysis.analyse`` at the time of the
    call (what the delta shield uses too; a planted defect replaces it)."""
    from hypothesis import settings

    @given(spec=specs(min_states=1).filter(lambda s: s.n <= 4),
           tol=st.sampled_from([1e-10, 1e-6, 1e-3]), data=st.data())
    @settings(**given_settings)
    def check(spec: Spec, tol: float, data: Any) -> None:
        truth = np.array([[float(x) for x in row] for row in exact_unbounded(spec)])
        mdp = spec.mdp()
        analysis = analysis_module.analyse(mdp, None, tol=tol)
        upper, lower = analysis.action_risk, analysis.action_risk_lower
        for s, a in np.argwhere((upper < truth - SLACK) | (upper > truth + tol + SLACK)):
            raise AssertionError(
                f"state {s} action {a}: analyse(tol={tol}) reports {upper[s, a]!r}, the "
                f"least probability of ever failing is {truth[s, a]!r} ({spec})")
        assert np.all(lower <= truth + SLACK), (lower, truth)
        assert analysis.gap <= tol, analysis.gap
        values = sorted(set(truth[(truth > 0) & (truth < 1)].tolist()))
        delta = data.draw((st.sampled_from(values) if values else st.nothing())
                          | st.floats(0.0, 1.0), label="delta")
        shield = delta_shield(mdp, delta)
        for s in range(spec.n):
            too_risky = shield.action_mask(s) & (truth[s] > delta + SLACK)
            assert not too_risky.any(), (
                f"state {s}: delta_shield({delta}) permits {np.flatnonzero(too_risky)}, "
                f"whose least risk of ever failing is above delta ({truth[s].tolist()})")
        record("the bounds differ" if np.any(upper != lower) else "the bounds meet")

    return check


test_unbounded_analysis_is_an_upper_bound = unbounded_is_an_upper_bound()


# --------------------------------------------------------------------------- (b) ties
@st.composite
def dyadic_specs(draw: Any) -> Spec:
    """MDPs as ``specs`` draws them, with every outcome's probability a multiple of 1/4
    (four quarters dealt among 1-4 columns: states, FAIL or DONE)."""
    n, k = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    rows: list[tuple[tuple[int, int], ...]] = []
    for r in range(n * k):
        if r % k and draw(st.integers(0, 4)) == 0:
            rows.append(())  # an action without outcomes
            continue
        quarters = draw(st.lists(st.integers(0, n + 1), min_size=4, max_size=4))
        rows.append(tuple(sorted(Counter(quarters).items())))
    unsafe = tuple(draw(st.integers(0, 3)) == 0 for _ in range(n))
    available = tuple(tuple(a == 0 or draw(st.integers(0, 5)) > 0 for a in range(k))
                      for _ in range(n))
    return Spec(n, k, tuple(rows), unsafe, available)


#: Pinned: one state; action 0 fails with 1/4 and ends safely with 3/4; action 1 stays
#: with 3/4: its risk within 2 steps is 1/4 + 3/4 * 1/4 = 7/16 (state 0 is column 0,
#: FAIL column 1, DONE column 2).
ONE_QUARTER = Spec(1, 2, (((1, 1), (2, 3)), ((0, 3), (1, 1))), (False,), ((True, True),))


def delta_permits_its_ties(build: Callable[[FiniteMDP, float, int], Shield] = delta_shield,
                           **given_settings: Any) -> Callable[[], None]:
    """The property (b) for shields made by ``build(mdp, delta, horizon)``."""
    from hypothesis import settings

    @given(spec=dyadic_specs(), horizon=st.integers(1, 5), pick=st.integers(0, 63),
           other=st.none() | st.floats(0.0, 1.0))
    @example(spec=ONE_QUARTER, horizon=1, pick=0, other=None)  # delta = 1/4 exactly
    @example(spec=ONE_QUARTER, horizon=2, pick=1, other=None)  # delta = 7/16 exactly
    @settings(**given_settings)
    def check(spec: Spec, horizon: int, pick: int, other: float | None) -> None:
        exact = exact_risk(spec, horizon)
        values = sorted({x for row in exact for x in row})
        delta = float(values[pick % len(values)]) if other is None else other
        shield = build(spec.mdp(), delta, horizon)
        for s in range(spec.n):
            risk, mask = shield.risk(s), shield.action_mask(s)
            for a in range(spec.k):
                assert risk[a] == exact[s][a], (
                    f"state {s} action {a}: risk {risk[a]!r}, exactly {exact[s][a]} ({spec})")
                assert mask[a] == (exact[s][a] <= delta), (
                    f"state {s} action {a}: risk {exact[s][a]} within {horizon} steps, delta "
                    f"{delta!r}: permitted={bool(mask[a])} ({spec})")
                if exact[s][a] == delta:
                    record("a risk exactly at delta")

    return check


test_delta_shield_permits_a_risk_exactly_at_delta = delta_permits_its_ties()


# --------------------------------------------------------------------------- planted
def lower_bound_returned(mdp: FiniteMDP, horizon: int | None = None, **kwargs: Any
                         ) -> SafetyAnalysis:
    """Defect: the unbounded analysis returns the lower bound of its interval iteration
    (the value iteration from 0, stopped when the interval is within ``tol``)."""
    analysis = ANALYSE(mdp, horizon, **kwargs)
    lower = analysis.action_risk_lower
    states = np.where(mdp.available, lower, np.inf).min(axis=1)
    return analysis._replace(action_risk=lower, state_risk=states)


def strict_delta_shield(mdp: FiniteMDP, delta: float, horizon: int) -> Shield:
    """Defect: permits ``risk < delta`` (for floats, ``<=`` the next float below delta)."""
    return delta_shield(mdp, float(np.nextafter(delta, 0.0)) if delta > 0 else 0.0, horizon)


def test_catches_an_analysis_that_returns_its_lower_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    plant(monkeypatch, ANALYSE, lower_bound_returned)
    with pytest.raises(FAILS, match="the least probability of ever failing"):
        unbounded_is_an_upper_bound(phases=no_shrink_settings().phases)()


def test_catches_a_delta_shield_that_compares_with_less_than() -> None:
    with pytest.raises(FAILS, match="permitted=False"):
        delta_permits_its_ties(strict_delta_shield, phases=no_shrink_settings().phases)()
