"""Properties of the formal shields (:mod:`shieldkit.formal`), each against a reference
written here from the definitions, on small MDPs drawn by Hypothesis (1-5 states, 1-3
actions, 1-3 outcomes per action among the states, FAIL and DONE, with integer weights
so that ties and exact thresholds happen; some actions without outcomes or unavailable,
some unsafe states):

(a) *delta shield*: ``delta_shield(mdp, delta, H)`` permits exactly the actions whose
    least probability of failing within H steps is at most ``delta`` (so never one above
    it), the exact risk computed in rational arithmetic by plain recursion over the
    drawn table (no sparse matrices, no graph pruning, no early stop). ``delta`` is
    drawn half of the time as one of the exact risks within H or H - 1 steps: the
    boundaries.
(b) *winning region*: on deterministic MDPs a ``RuleBasedStateMachine`` walks through
    ``winning_region_shield`` with arbitrary proposals (and, inside the region, with
    proposals that would leave it): from a winning state (by a fixed point computed
    here) it never reaches the unsafe set, and it stays in the region; the shield's
    mask is the set of winning actions; jumps to any state show that outside the
    region nothing is permitted.
(c) *risk budget*: a machine over random stochastic MDPs, arbitrary proposals and
    environment masks, outcomes chosen by Hypothesis among the possible ones: the
    budget follows the documented update, never goes negative, stays <= 1 and >= v(s)
    (while no environment mask has forced an overdraft), every executed action fits it,
    and it is a supermartingale: over the outcomes of each step, E[next budget, 1 on
    failure] <= the budget (the guarantee's proof, checked step by step on the real
    shield's updates).

Planted defects at the end: a delta shield reading the horizon H - 1, a winning region
that ignores the failures of one action, a budget update that forgets to subtract
q(s, a), and a budget rule that reads the episode's initial budget.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from properties._defects import ForgetsTheCharge
from properties._helpers import FAILS, no_shrink_settings, record
from properties._mdps import Spec, exact_risk, keeps, region_of, specs
from shieldkit import Shield
from shieldkit.formal import (
    FiniteMDP,
    RiskBudgetShield,
    analyse,
    delta_shield,
    winning_region_shield,
)

# --------------------------------------------------------------------------- (a) delta
TOL = 1e-12


def delta_permits_exactly(build: Callable[[FiniteMDP, float, int], Shield] = delta_shield,
                          **given_settings: Any) -> Callable[[], None]:
    """The property (a) for shields made by ``build(mdp, delta, horizon)``."""

    @given(spec=specs(), horizon=st.integers(1, 6), data=st.data())
    @hypothesis_settings(**given_settings)
    def check(spec: Spec, horizon: int, data: Any) -> None:
        exact = exact_risk(spec, horizon)
        shorter = exact_risk(spec, horizon - 1) if horizon > 1 else exact
        # the boundaries: this horizon's exact risks and the one before's
        values = sorted({float(x) for q in (exact, shorter) for row in q for x in row})
        delta = data.draw(st.sampled_from(values) | st.floats(0.0, 1.0), label="delta")
        shield = build(spec.mdp(), delta, horizon)
        for s in range(spec.n):
            mask = shield.action_mask(s)
            for a in range(spec.k):
                risk = float(exact[s][a])
                assert not (mask[a] and risk > delta + TOL), (
                    f"state {s} action {a}: permitted, but P(fail within {horizon}) = "
                    f"{risk!r} > delta = {delta!r} ({spec})")
                assert mask[a] or risk > delta - TOL, (
                    f"state {s} action {a}: blocked, but P(fail within {horizon}) = "
                    f"{risk!r} <= delta = {delta!r} ({spec})")
                if abs(risk - delta) <= TOL:
                    record("an action's risk exactly at delta")
                if float(shorter[s][a]) <= delta < risk:
                    record("an action safe for H - 1 steps, not for H")
            record("nothing permitted" if not mask.any() else
                   "everything permitted" if mask.all() else "some actions blocked")

    return check


test_delta_shield_permits_exactly_the_actions_within_delta = delta_permits_exactly()


# --------------------------------------------------------------------------- (b) region
def winning_machine(build: Callable[[FiniteMDP], Shield] = winning_region_shield, *,
                    check_mask: bool = True) -> type[RuleBasedStateMachine]:
    """Walks a deterministic MDP through the shield ``build(mdp)`` (see (b));
    ``check_mask=False`` leaves only the walk's own claims (safety, staying inside)."""

    class WinningWalk(RuleBasedStateMachine):
        """From a winning state the walk never reaches FAIL and never leaves the
        region; outside it, after a jump, nothing is permitted and nothing is claimed."""

        @initialize(spec=specs(deterministic=True, min_states=2, waiting=True),
                    start=st.integers(0, 4))
        def build(self, spec: Spec, start: int) -> None:
            self.spec = spec
            self.region = region_of(spec)
            self.winning = [s for s in range(spec.n) if self.region[s]]
            self.shield = build(spec.mdp())
            if not self.winning:
                record("empty winning region")
            self.restart(start)

        @rule(start=st.integers(0, 4))
        def restart(self, start: int) -> None:
            """A new walk from a winning state (from state 0 if there is none)."""
            self.state = self.winning[start % len(self.winning)] if self.winning else 0
            self.inside = self.region[self.state]

        @rule(place=st.integers(0, 4))
        def jump(self, place: int) -> None:
            """Anywhere (unsafe states included): the claim holds only from the region."""
            self.state = place % self.spec.n
            self.inside = self.region[self.state]
            if not self.inside:
                record("outside the region")

        @rule(proposal=st.integers(0, 2), start=st.integers(0, 4))
        def step(self, proposal: int, start: int) -> None:
            """Propose any action; execute the shield's. A walk that ends restarts."""
            spec, s = self.spec, self.state
            decision = self.shield.decide(s, proposal % spec.k)
            if decision.overridden:
                record("proposal blocked")
            if not spec.rows[s * spec.k + decision.action]:
                assert not self.inside, f"state {s}: executed an action without outcomes"
                record("outside the region: executed an action without outcomes")
                self.restart(start)
                return
            col = spec.outcomes(s, decision.action)[0][0]
            if col == spec.n:
                assert not self.inside, (
                    f"reached the unsafe set from winning state {s} with action "
                    f"{decision.action} ({spec})")
                record("outside the region: failed")
                self.restart(start)
            elif col == spec.n + 1:
                record("episode ended safely")
                self.restart(start)
            else:
                assert not self.inside or self.region[col], (
                    f"left the winning region: {s} -> {col} with action {decision.action}")
                if self.inside:
                    record("a step inside the region")
                self.state = col
                self.inside = self.region[col]

        def _losing(self) -> list[int]:
            return [a for a in range(self.spec.k)
                    if not keeps(self.spec, self.region, self.state, a)]

        @precondition(lambda self: self.inside and self._losing())
        @rule(choice=st.integers(0, 2), start=st.integers(0, 4))
        def propose_a_losing_action(self, choice: int, start: int) -> None:
            """Inside the region, propose an action that could leave it: the shield must
            replace it by a winning one."""
            losing = self._losing()
            proposal = losing[choice % len(losing)]
            decision = self.shield.decide(self.state, proposal)
            assert decision.overridden and decision.action not in losing, (
                f"state {self.state}: proposal {proposal} could leave the region, the "
                f"shield executed {decision.action}")
            record("a losing proposal inside the region")
            self.step(decision.action, start)  # the executed (winning) action, proposed

        @invariant()
        def mask_is_the_winning_actions(self) -> None:
            if not check_mask:
                return
            mask = self.shield.action_mask(self.state)
            expected = [self.region[self.state] and keeps(self.spec, self.region,
                                                          self.state, a)
                        for a in range(self.spec.k)]
            assert mask.tolist() == expected, (self.state, mask, expected)

    return WinningWalk


TestWinningRegionWalk = winning_machine().TestCase
TestWinningRegionWalk.settings = hypothesis_settings()  # the profile, health checks on


# --------------------------------------------------------------------------- (c) budget
SLACK = 1e-12


def budget_in(shield: RiskBudgetShield, s: int) -> float:
    """The budget the shield's next ``decide`` (in ``s``) uses, charging nothing."""
    return float(shield.budget_at())


def budget_after(shield: RiskBudgetShield, s: int, a: int, col: int) -> float:
    """The budget after the step ``s --a--> col``, observed by a copy of the shield."""
    other = copy.copy(shield)
    other.observe(s, a, col)
    return float(other.budget)


def budget_machine(shield_cls: type[RiskBudgetShield] = RiskBudgetShield
                   ) -> type[RuleBasedStateMachine]:
    """Walks random stochastic MDPs through ``shield_cls(mdp, delta)`` (see (c))."""

    class BudgetWalk(RuleBasedStateMachine):
        """The budget's bookkeeping along any walk."""

        @initialize(spec=specs(min_states=2, waiting=True), start=st.integers(0, 4),
                    data=st.data())
        def build(self, spec: Spec, start: int, data: Any) -> None:
            q = analyse(spec.mdp()).action_risk
            # delta: one of the risky actions' risks (a budget spent exactly), any
            # number, 0 or 1
            risky = sorted(set(q[(q > 0) & (q < 1)].tolist()))
            delta = data.draw((st.sampled_from(risky) if risky else st.nothing())
                              | st.floats(0, 1) | st.sampled_from([0.0, 1.0]), label="delta")
            self.setup(spec, delta, start)

        def setup(self, spec: Spec, delta: float, start: int) -> None:
            self.spec = spec
            self.mdp = spec.mdp()
            analysis = analyse(self.mdp)
            self.q, self.v = analysis.action_risk, analysis.state_risk
            self.delta = delta
            self.shield = shield_cls(self.mdp, delta)
            self.restart(start)

        @rule(start=st.integers(0, 9))
        def restart(self, start: int) -> None:
            """A new episode (also in mid-episode): ``start`` < 5 from a state whose risk
            is within delta if there is one, else from any state (its risk may exceed
            delta)."""
            low = [s for s in range(self.spec.n) if self.v[s] <= self.delta]
            s = low[start % len(low)] if start < 5 and low else start % self.spec.n
            self.shield.start_episode(s)
            self.state, self.budget, self.overdrawn = s, max(self.delta, self.v[s]), False
            if self.v[s] > self.delta:
                record("episode starts above delta")
            assert self.shield.budget == self.budget == self.shield.episode_bound


        @rule(proposal=st.integers(0, 2), outcome=st.integers(0, 2),
              env_mask=st.none() | st.lists(st.booleans(), min_size=3, max_size=3))
        def step(self, proposal: int, outcome: int, env_mask: list[bool] | None) -> None:
            """Propose any action (under an environment mask, sometimes); then any
            possible outcome. An episode that ended restarts (at ``outcome``)."""
            if self.state is None:
                self.restart(outcome)
            s, k = self.state, self.spec.k
            mask = None if env_mask is None else np.array(env_mask[:k])
            self._decide_and_draw(s, proposal % k, outcome, mask)

        @rule(outcome=st.integers(0, 2))
        def spend(self, outcome: int) -> None:
            """Propose the riskiest action that fits the budget (an agent that spends
            it all; the budget is then exactly v(s') on arrival)."""
            if self.state is None:
                self.restart(outcome)
            s = self.state
            b = budget_in(self.shield, s)
            fitting = np.where(self.mdp.available[s] & (self.q[s] <= b), self.q[s], -1.0)
            self._decide_and_draw(s, int(np.argmax(fitting)), outcome, None)

        def _unaffordable(self) -> list[int]:
            s = self.state
            b = budget_in(self.shield, s)
            return [a for a in range(self.spec.k) if self.mdp.available[s, a]
                    and self.q[s, a] > b]

        @precondition(lambda self: self.state is not None and self._unaffordable())
        @rule(choice=st.integers(0, 2), outcome=st.integers(0, 2))
        def propose_beyond_the_budget(self, choice: int, outcome: int) -> None:
            """Propose an available action that does not fit: it must be replaced."""
            options = self._unaffordable()
            proposal = options[choice % len(options)]
            decision = self._decide_and_draw(self.state, proposal, outcome, None)
            assert decision.overridden and decision.action not in options, (
                f"proposal {proposal} beyond the budget, {decision.action} executed")
            record("a proposal beyond the budget")

        def _decide_and_draw(self, s: int, proposal: int, outcome: int,
                             mask: np.ndarray | None) -> Any:
            decision = self.shield.decide(s, proposal, action_mask=mask)
            b = self.shield.budget
            assert b == pytest.approx(self.budget, abs=SLACK), (
                f"budget {b}, the documented update gives {self.budget}")
            a = decision.action
            fits = (self.q[s] <= b) & self.mdp.available[s]
            if mask is not None:
                fits &= mask
            np.testing.assert_array_equal(decision.permitted, fits)
            if (self.mdp.available[s] & (self.q[s] > b)
                    & (self.q[s] <= self.shield.episode_bound)).any():
                record("an action above the remaining budget, within the initial one")
            if self.q[s, a] > b:
                assert not fits.any(), (f"state {s}: executed {a} with q = {self.q[s, a]} "
                                        f"above the budget {b}, {fits} fit")
                record("overdraft forced by an environment mask")
                self.overdrawn = True
            else:
                record("proposal blocked" if decision.overridden else "proposal fits")
                # the supermartingale step: E[next budget] <= b (1 on failure)
                mean = 0.0
                for col, p in self.mdp.successors(s, a).items():
                    nxt = (1.0 if col == self.mdp.fail else b - self.q[s, a]
                           if col == self.mdp.done else budget_after(self.shield, s, a, col))
                    mean += p * nxt
                assert mean <= b + 1e-9, (
                    f"state {s} action {a}: the expected next budget {mean} exceeds {b}")
            cols = list(self.mdp.successors(s, a))
            if not cols:  # an environment mask left nothing that fits
                assert mask is not None and decision.no_safe_action, (s, a, decision)
                record("executed an action without outcomes")
                self.state = None
                return decision
            col = cols[outcome % len(cols)]
            if col >= self.spec.n:
                record("episode failed" if col == self.mdp.fail else "episode ended")
                self.state = None
                return decision
            self.shield.observe(s, a, col)
            self.budget = min(1.0, self.v[col] + max(b - self.q[s, a], 0.0))
            self.state = col
            return decision

        @invariant()
        def budget_bounds(self) -> None:
            if self.state is None:
                return
            b = budget_in(self.shield, self.state)
            assert 0.0 <= b <= 1.0, f"budget {b}"
            if not self.overdrawn:
                assert b >= self.v[self.state] - SLACK, (
                    f"budget {b} below the least risk {self.v[self.state]} of state "
                    f"{self.state}: the safest action would not fit")

    return BudgetWalk


TestRiskBudgetWalk = budget_machine().TestCase
TestRiskBudgetWalk.settings = hypothesis_settings()


# --------------------------------------------------------------------------- planted
def horizon_one_short(mdp: FiniteMDP, delta: float, horizon: int) -> Shield:
    """Defect: a delta shield that reads the horizon H - 1."""
    return delta_shield(mdp, delta, max(1, horizon - 1))


def ignores_one_actions_failures(mdp: FiniteMDP) -> Shield:
    """Defect: a winning region computed as if the last action's FAIL outcomes ended
    safely (the last: action 0 is the "wait" of half of the drawn MDPs)."""
    matrix = mdp.transitions.tolil()
    for s in range(mdp.n_states):
        r = mdp.row(s, mdp.n_actions - 1)
        p = matrix[r, mdp.fail]
        if p:
            matrix[r, mdp.fail] = 0.0
            matrix[r, mdp.done] = matrix[r, mdp.done] + p
    return winning_region_shield(FiniteMDP(mdp.n_states, mdp.n_actions, matrix.tocsr(),
                                           mdp.available, mdp.unsafe_states, mdp.initial))




class PermitsUpToTheEpisodeBound(RiskBudgetShield):
    """Defect: permits what fits the episode's initial budget, not the remaining one
    (the budget is charged, but the rule reads the wrong number)."""

    def restrict(self, memory, observation, row):
        return super().restrict(self._bounds[0], observation, row)


def test_catches_a_delta_shield_reading_the_wrong_horizon():
    with pytest.raises(FAILS, match="permitted, but"):
        delta_permits_exactly(horizon_one_short, phases=no_shrink_settings().phases)()


@pytest.mark.parametrize("check_mask", [True, False], ids=["with-mask", "walk-only"])
def test_catches_a_winning_region_that_ignores_one_actions_failures(check_mask):
    """Also without the mask invariant: the walk itself reaches FAIL (or leaves the
    region) from a winning state."""
    with pytest.raises(FAILS, match=None if check_mask else
                       "reached the unsafe set|left the winning region|could leave"):
        run_state_machine_as_test(winning_machine(ignores_one_actions_failures,
                                                  check_mask=check_mask),
                                  settings=no_shrink_settings())


@pytest.mark.parametrize("defect", [ForgetsTheCharge, PermitsUpToTheEpisodeBound],
                         ids=lambda d: d.__name__)
def test_catches_a_broken_budget(defect):
    # Up to 200 examples: the second defect needs a spent budget and, later in the
    # episode, an action between the remaining and the initial budget (the pinned
    # scenario below has one); the search stops at the first failure.
    with pytest.raises(FAILS):
        run_state_machine_as_test(budget_machine(defect),
                                  settings=hypothesis_settings(no_shrink_settings(),
                                                               max_examples=200))


#: Pinned: s0 gambles (FAIL 1/2, else on to s1) or ends safely; s1 gambles (FAIL 1/3,
#: else DONE) or ends safely. With delta = 1/2, spending it all on s0's gamble leaves
#: nothing for s1's, which the initial budget would still cover.
TWO_GAMBLES = Spec(2, 2, (((2, 1), (1, 1)), ((3, 1),), ((2, 1), (3, 2)), ((3, 1),)),
                   (False, False), ((True, True), (True, True)))


def _pinned_two_gambles(shield_cls: type[RiskBudgetShield] = RiskBudgetShield) -> Any:
    assert [[float(x) for x in row] for row in exact_risk(TWO_GAMBLES, 3)] == [
        [0.5, 0.0], [1 / 3, 0.0]]
    assert region_of(TWO_GAMBLES) == [True, True]
    machine = budget_machine(shield_cls)()
    machine.setup(TWO_GAMBLES, 0.5, 0)
    machine.spend(0)  # s0's gamble, survived: on to s1 with budget 0
    machine.budget_bounds()
    machine.step(0, 0, None)  # propose s1's gamble: it no longer fits
    return machine


def test_pinned_two_gambles():
    machine = _pinned_two_gambles()
    assert machine.shield.budget == 0.0 and machine.state is None  # ended safely


def test_pinned_two_gambles_catch_a_rule_that_reads_the_initial_budget():
    with pytest.raises(AssertionError, match="Arrays are not equal"):
        _pinned_two_gambles(PermitsUpToTheEpisodeBound)
