"""References for the specification suites, written from the definitions (not tests).

- :func:`holds`: the past-time semantics of a formula on a finite trace, by direct
  quantification over the earlier steps (no memory, no automaton);
- :func:`formula_trees` / :func:`render`: Hypothesis-drawn formulas as plain tuples and
  their text (parsed by the library, evaluated here by :func:`holds`);
- :func:`automata`, :func:`labelled_mdps`: small random automata and MDPs with state
  labels;
- :func:`path_risk`: the least probability, over history-dependent policies, that a run
  of the MDP violates the specification within H steps, by enumerating the paths and
  running the automaton on each path's labels (no product).

Shared by ``tests/specs`` and ``properties/test_spec_properties.py``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from hypothesis import strategies as st

from shieldkit.formal import FiniteMDP
from shieldkit.specs import Automaton

Tree = tuple[Any, ...]
Trace = Sequence[frozenset[str]]
PROPS = ("p", "q")
UNARY = ("not", "Y", "Z", "O", "H")
BINARY = ("and", "or", "implies", "iff", "S")


# ---------------------------------------------------------------------- semantics
def holds(tree: Tree, trace: Trace, i: int) -> bool:
    """Whether ``tree`` holds at step ``i`` of ``trace`` (0-based), from the definitions."""
    op = tree[0]
    if op == "atom":
        return tree[1] in trace[i]
    if op == "true":
        return True
    if op == "false":
        return False
    if op == "not":
        return not holds(tree[1], trace, i)
    if op in BINARY[:4]:
        a, b = holds(tree[1], trace, i), holds(tree[2], trace, i)
        return {"and": a and b, "or": a or b, "implies": (not a) or b, "iff": a == b}[op]
    if op == "Y":
        return i > 0 and holds(tree[1], trace, i - 1)
    if op == "Z":
        return i == 0 or holds(tree[1], trace, i - 1)
    if op == "O":
        return any(holds(tree[1], trace, j) for j in range(i + 1))
    if op == "H":
        return all(holds(tree[1], trace, j) for j in range(i + 1))
    if op == "S":
        return any(holds(tree[2], trace, j)
                   and all(holds(tree[1], trace, m) for m in range(j + 1, i + 1))
                   for j in range(i + 1))
    if op == "O<=":
        return any(holds(tree[2], trace, j) for j in range(max(0, i - tree[1]), i + 1))
    if op == "H<=":
        return all(holds(tree[2], trace, j) for j in range(max(0, i - tree[1]), i + 1))
    raise ValueError(op)


def violated_at(tree: Tree, trace: Trace) -> list[bool]:
    """Per step, whether ``G tree`` has been violated by then (cumulative)."""
    out, bad = [], False
    for i in range(len(trace)):
        bad = bad or not holds(tree, trace, i)
        out.append(bad)
    return out


def render(tree: Tree) -> str:
    """The tree in the library's syntax, fully parenthesised."""
    op = tree[0]
    if op == "atom":
        return tree[1]
    if op in ("true", "false"):
        return op
    if op == "not":
        return f"!({render(tree[1])})"
    if op in ("Y", "Z", "O", "H"):
        return f"{op} ({render(tree[1])})"
    if op in ("O<=", "H<="):
        return f"{op[0]}[<={tree[1]}] ({render(tree[2])})"
    symbol = {"and": "&", "or": "|", "implies": "->", "iff": "<->", "S": "S"}[op]
    return f"({render(tree[1])}) {symbol} ({render(tree[2])})"


def formula_trees(props: Sequence[str] = PROPS, max_leaves: int = 6,
                  max_bound: int = 3) -> st.SearchStrategy[Tree]:
    """Random formula trees over ``props`` with every operator of the language."""
    leaves = st.one_of(st.sampled_from([("atom", p) for p in props]),
                       st.sampled_from([("true",), ("false",)]))

    def extend(children: st.SearchStrategy[Tree]) -> st.SearchStrategy[Tree]:
        return st.one_of(
            st.tuples(st.sampled_from(UNARY), children),
            st.tuples(st.sampled_from(BINARY), children, children),
            st.tuples(st.sampled_from(("O<=", "H<=")), st.integers(0, max_bound), children))

    return st.recursive(leaves, extend, max_leaves=max_leaves)


def all_traces(props: Sequence[str], length: int) -> list[tuple[frozenset[str], ...]]:
    """Every trace of exactly ``length`` valuations over ``props``."""
    letters = [frozenset(p for i, p in enumerate(props) if x >> i & 1)
               for x in range(2 ** len(props))]
    return list(itertools.product(letters, repeat=length))


def all_letter_traces(n_props: int, length: int) -> np.ndarray:
    """Every trace of ``length`` letters over ``n_props`` propositions as rows, shape
    (2 ** (n_props * length), length)."""
    letters = np.arange(2 ** n_props)
    return np.array(list(itertools.product(letters, repeat=length)),
                    dtype=np.int64).reshape(-1, length)


def rejections(automaton: Automaton, traces: np.ndarray) -> np.ndarray:
    """Per trace (row of letters) and step, whether the run is in a bad state after it,
    shape of ``traces``; read off the table step by step, for many traces at once."""
    q = np.full(len(traces), automaton.initial)
    out = np.zeros(traces.shape, dtype=bool)
    for t in range(traces.shape[1]):
        q = automaton.table[q, traces[:, t]]
        out[:, t] = automaton.bad[q]
    return out


# ---------------------------------------------------------------------- random models
@st.composite
def automata(draw: st.DrawFn, props: Sequence[str] = PROPS, max_states: int = 4, *,
             one_bad: bool = False) -> Automaton:
    """A random total automaton over ``props``; its bad states (maybe none) absorb.
    ``one_bad``: exactly one bad state, the last, and a good initial state (at least two
    states): a violation is possible but not everywhere, as in a specification."""
    n = draw(st.integers(2 if one_bad else 1, max_states))
    letters = 2 ** len(props)
    table = np.array(draw(st.lists(st.integers(0, n - 1), min_size=n * letters,
                                   max_size=n * letters))).reshape(n, letters)
    if one_bad:
        bad = np.arange(n) == n - 1
    else:
        bad = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        bad[0] = bad[0] and draw(st.booleans())  # an initial bad state now and then
    table[bad] = np.flatnonzero(bad)[0] if bad.any() else 0
    return Automaton(tuple(props), table, 0, bad)


@st.composite
def labelled_mdps(draw: st.DrawFn, props: Sequence[str] = PROPS, max_states: int = 4,
                  max_actions: int = 2, *, failures: bool = True
                  ) -> tuple[FiniteMDP, dict[str, list[int]]]:
    """A random MDP (1-3 outcomes per row among the states, FAIL and DONE; some unsafe
    states, some unavailable actions) and random state labels for ``props``.
    ``failures=False``: no FAIL and no unsafe state (at least two states), so that every
    risk is the specification's."""
    n = draw(st.integers(1 if failures else 2, max_states))
    k = draw(st.integers(1, max_actions))
    rows, cols, probs = [], [], []
    columns = st.integers(0, n + 1) if failures else st.integers(0, n).map(
        lambda c: c + (c == n))  # the states or DONE
    for r in range(n * k):
        targets = draw(st.lists(columns, min_size=1, max_size=3, unique=True))
        weights = draw(st.lists(st.integers(1, 4), min_size=len(targets),
                                max_size=len(targets)))
        for col, w in zip(targets, weights, strict=True):
            rows.append(r)
            cols.append(col)
            probs.append(w / sum(weights))
    available = np.array(draw(st.lists(st.booleans(), min_size=n * k, max_size=n * k)))
    available = available.reshape(n, k)
    available[:, 0] = True
    unsafe = np.array(draw(st.lists(st.integers(0, 5), min_size=n, max_size=n))) == 0
    unsafe &= failures
    mdp = FiniteMDP.from_outcomes(n, k, rows, cols, probs, unsafe_states=unsafe,
                                  available=available)
    labels = {p: draw(st.lists(st.integers(0, n - 1), unique=True)) for p in props}
    return mdp, labels


# ---------------------------------------------------------------------- path risk
def path_risk(mdp: FiniteMDP, automaton: Automaton, labels: dict[str, list[int]],
              start: int, action: int, horizon: int,
              terminal: np.ndarray | None = None, automaton_state: int | None = None
              ) -> float:
    """The least probability of a violation within ``horizon`` steps after taking
    ``action`` in MDP state ``start`` (the first step), minimised over history-dependent
    policies, by enumerating paths.

    A path is violated when the automaton run over the labels of its states (the start
    included, each label read on entering) is not a safe prefix, or when it reaches the
    MDP's FAIL (or starts in an unsafe state). DONE ends a path safely; entering a
    ``terminal`` state ends it after its label is read. With ``automaton_state``, the
    start's label counts as read already, with the automaton in that state.
    """
    table = mdp.transitions.toarray().reshape(mdp.n_states, mdp.n_actions, mdp.n_states + 2)
    n = mdp.n_states
    terminal = np.zeros(n, dtype=bool) if terminal is None else terminal

    def label(s: int) -> frozenset[str]:
        return frozenset(p for p, states in labels.items() if s in states)

    def bad(path: tuple[int, ...]) -> bool:
        if automaton_state is None:
            return not automaton.is_safe_prefix([label(s) for s in path])
        run = automaton.run([label(s) for s in path[1:]], start=automaton_state)
        return bool(automaton.bad[[automaton_state, *run.tolist()]].any())

    def q_value(path: tuple[int, ...], a: int, h: int) -> float:
        row = table[path[-1], a]
        if row.sum() == 0:
            return 1.0  # an action without outcomes fails closed
        total = row[n]
        for s2 in np.flatnonzero(row[:n]).tolist():
            longer = (*path, s2)
            if bad(longer):
                total += row[s2]
            elif not terminal[s2]:
                total += row[s2] * value(longer, h - 1)
        return float(total)

    def value(path: tuple[int, ...], h: int) -> float:
        if h == 0:
            return 0.0
        return min(q_value(path, a, h) for a in range(mdp.n_actions)
                   if mdp.available[path[-1], a])

    if mdp.unsafe_states[start] or bad((start,)):
        return 1.0
    return q_value((start,), action, horizon)
