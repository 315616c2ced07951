"""Small finite MDPs drawn by Hypothesis, and references computed from them in exact
arithmetic: shared by the formal suites (``test_formal_properties``,
``test_formal_bounds``). Not tests themselves."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from hypothesis import strategies as st

from shieldkit.formal import FiniteMDP


@dataclass(frozen=True)
class Spec:
    """A drawn MDP as plain tuples: ``rows[s * k + a]`` = ((column, weight), ...), the
    columns being states, ``n`` (FAIL) or ``n + 1`` (DONE)."""

    n: int
    k: int
    rows: tuple[tuple[tuple[int, int], ...], ...]
    unsafe: tuple[bool, ...]
    available: tuple[tuple[bool, ...], ...]

    def outcomes(self, s: int, a: int) -> list[tuple[int, Fraction]]:
        """(column, exact probability of the float the library is given), with entries
        into an unsafe state routed to FAIL, as the builders do."""
        row = self.rows[s * self.k + a]
        total = sum(w for _, w in row)
        out: dict[int, Fraction] = {}
        for col, weight in row:
            col = self.n if col < self.n and self.unsafe[col] else col
            out[col] = out.get(col, Fraction(0)) + Fraction(weight / total)
        return sorted(out.items())

    def usable(self, s: int, a: int) -> bool:
        return self.available[s][a] and bool(self.rows[s * self.k + a])

    def mdp(self) -> FiniteMDP:
        rows, cols, probs = [], [], []
        for r, row in enumerate(self.rows):
            total = sum(w for _, w in row)
            for col, weight in row:
                rows.append(r)
                cols.append(col)
                probs.append(weight / total)
        return FiniteMDP.from_outcomes(self.n, self.k, rows, cols, probs,
                                       unsafe_states=list(self.unsafe),
                                       available=[list(a) for a in self.available])


@st.composite
def specs(draw: Any, *, deterministic: bool = False, min_states: int = 1,
          waiting: bool = False) -> Spec:
    """``waiting``: half of the MDPs get a safe "wait" (action 0 stays) in every state,
    FrozenLake's shape: a safe region to spend a risk budget from."""
    n = draw(st.integers(min_states, 5))
    k = draw(st.integers(2 if waiting else 1, 3))
    wait = waiting and draw(st.booleans())
    rows: list[tuple[tuple[int, int], ...]] = []
    for r in range(n * k):
        if wait and r % k == 0:
            rows.append(((r // k, 1),))
        elif r % k and draw(st.integers(0, 4)) == 0:
            rows.append(())  # an action without outcomes
        elif deterministic:
            rows.append(((draw(st.integers(0, n + 1)), 1),))
        else:
            cols = draw(st.lists(st.integers(0, n + 1), min_size=1, max_size=3, unique=True))
            weights = draw(st.lists(st.integers(1, 4), min_size=len(cols),
                                    max_size=len(cols)))
            rows.append(tuple(zip(cols, weights, strict=True)))
    unsafe = tuple(draw(st.integers(0, 3)) == 0 for _ in range(n))
    available = tuple(tuple(a == 0 or draw(st.integers(0, 5)) > 0 for a in range(k))
                      for _ in range(n))
    return Spec(n, k, tuple(rows), unsafe, available)


def exact_risk(spec: Spec, horizon: int) -> list[list[Fraction]]:
    """q_H(s, a) in rational arithmetic: ``q_h = P(FAIL) + sum P(s') v_{h-1}(s')``,
    ``v_h = min`` over the usable actions, ``v_0 = 0``; 1 in an unsafe state and for an
    action without outcomes."""
    n, k = spec.n, spec.k
    v = [Fraction(0)] * n
    q: list[list[Fraction]] = []
    for _ in range(horizon):
        q = []
        for s in range(n):
            row = []
            for a in range(k):
                if spec.unsafe[s] or not spec.rows[s * k + a]:
                    row.append(Fraction(1))
                    continue
                row.append(sum((p if col == n else Fraction(0) if col == n + 1 else p * v[col]
                                for col, p in spec.outcomes(s, a)), Fraction(0)))
            q.append(row)
        v = [min(q[s][a] for a in range(k) if spec.usable(s, a)) for s in range(n)]
    return q


def region_of(spec: Spec) -> list[bool]:
    """The winning region by its definition: the greatest set of safe states in which
    every state has a usable action whose every outcome is DONE or in the set."""
    inside = [not u for u in spec.unsafe]
    changed = True
    while changed:
        changed = False
        for s in range(spec.n):
            if inside[s] and not any(keeps(spec, inside, s, a) for a in range(spec.k)):
                inside[s] = False
                changed = True
    return inside


def keeps(spec: Spec, inside: list[bool], s: int, a: int) -> bool:
    return spec.usable(s, a) and all(col == spec.n + 1 or (col < spec.n and inside[col])
                                     for col, _ in spec.outcomes(s, a))
