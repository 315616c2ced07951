"""The product of a finite MDP with a safety automaton: again a :class:`FiniteMDP`.

A state of the product is a pair ``(s, q)``: the MDP state and the automaton state
*after reading the label of s* (the package's convention, :mod:`shieldkit.specs.labels`:
the automaton reads the label of the state entered). Taking ``a`` in ``(s, q)`` leads
with probability ``P(s' | s, a)`` to ``(s', delta(q, L(s, a, s')))``. The product's FAIL
is the violation: an outcome whose automaton state is bad, or the MDP's own failure (its
FAIL column and unsafe states stay failures: to check a specification alone, build the
MDP without an unsafe set). So ``analyse``, ``winning_region``, ``delta_shield``,
``winning_region_shield`` and ``RiskBudgetShield`` of :mod:`shieldkit.formal` apply to a
:class:`ProductMDP` unchanged, with the product index as the state.

- Only the part reachable from the initial pairs is built (breadth first, vectorised
  per layer); its states are numbered in that order, the initial pairs first.
- The initial pair of an MDP state ``s0`` is ``(s0, delta(q_init, L(s0)))``.
- A violating pair that is entered is a state of the product too, marked unsafe and
  absorbing (so the index of ``(s, q_bad)`` exists at run time), but the analysis never
  continues from it: entering it is FAIL.
- An MDP outcome that is DONE ends the episode before the automaton reads anything. For a
  specification that must judge the last step (entering the goal or a hole of FrozenLake),
  keep the terminal states as states and name them in ``terminal_states``
  (:func:`toy_text_mdp` builds such an MDP from a Gymnasium table): entering one, the
  automaton reads its label, and the outcome is FAIL if that is a violation, else DONE.

The map between product indices and pairs: ``ProductMDP.mdp_states`` and
``ProductMDP.automaton_states`` (index -> pair), :meth:`ProductMDP.state_of` and
:meth:`ProductMDP.states_of` (pair -> index).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from shieldkit._validation import check_int
from shieldkit.envs.transition_table import TransitionTable
from shieldkit.errors import InvalidInputError
from shieldkit.formal._inputs import shown, state_set
from shieldkit.formal.mdp import FiniteMDP, OutcomePredicate
from shieldkit.specs.automaton import Automaton
from shieldkit.specs.labels import Labeller, StateLabels
from shieldkit.specs.monitor import Monitor
from shieldkit.specs.past import compile_formula

#: Pairs are looked up in a dense array up to this many (n_states * automaton states).
DENSE_PAIRS = 1 << 24
_FAIL, _DONE = -1, -2  # sentinels until the number of product states is known


class _PairIndex:
    """Product index of each pair key ``s * n_q + q``: a dense array, or sorted keys."""

    def __init__(self, n_keys: int) -> None:
        self.count = 0
        self.dense = np.full(n_keys, -1, dtype=np.int64) if n_keys <= DENSE_PAIRS else None
        self.keys = np.zeros(0, dtype=np.int64)
        self.values = np.zeros(0, dtype=np.int64)

    def find(self, keys: np.ndarray) -> np.ndarray:
        """The index of each key, -1 for an unknown key."""
        if self.dense is not None:
            return self.dense[keys]
        pos = np.minimum(np.searchsorted(self.keys, keys), max(len(self.keys) - 1, 0))
        if not len(self.keys):
            return np.full(len(keys), -1, dtype=np.int64)
        return np.where(self.keys[pos] == keys, self.values[pos], -1)

    def assign(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The index of each key, numbering the unknown ones (in ascending key order);
        returns the indices and the new keys."""
        new = np.unique(keys[self.find(keys) < 0])
        numbers = self.count + np.arange(len(new), dtype=np.int64)
        self.count += len(new)
        if self.dense is not None:
            self.dense[new] = numbers
        else:
            keys_all = np.concatenate([self.keys, new])
            order = np.argsort(keys_all, kind="stable")
            self.keys = keys_all[order]
            self.values = np.concatenate([self.values, numbers])[order]
        return self.find(keys), new


class ProductMDP(FiniteMDP):
    """A :class:`~shieldkit.formal.FiniteMDP` over pairs (MDP state, automaton state).

    Built by :func:`product`; every attribute of a FiniteMDP is there, indexed by the
    product state.

    Attributes
    ----------
    base : FiniteMDP
        The MDP the product was built from.
    monitor : Monitor
        The automaton and the labeller (``monitor.start`` and ``monitor.step`` track the
        automaton state of a run).
    mdp_states, automaton_states : ndarray of int64, shape (n_states,)
        The pair of each product state, read-only.
    terminal_states : ndarray of bool, shape (base.n_states,)
        The MDP states whose entry ends the episode after the label is read.
    start_states : ndarray of int64, shape (n_starts,)
        The MDP states the product starts from (ascending); their initial pairs are the
        product states ``0 .. n_starts - 1``, in this order.
    """

    base: FiniteMDP
    monitor: Monitor
    mdp_states: np.ndarray
    automaton_states: np.ndarray
    terminal_states: np.ndarray
    start_states: np.ndarray
    _index: _PairIndex

    def __init__(self, n_states: int, n_actions: int, transitions: Any, available: Any,
                 unsafe_states: Any, initial: Any = None, *, base: FiniteMDP,
                 monitor: Monitor, mdp_states: np.ndarray, automaton_states: np.ndarray,
                 terminal_states: np.ndarray, start_states: np.ndarray,
                 index: _PairIndex | None = None) -> None:
        super().__init__(n_states, n_actions, transitions, available, unsafe_states, initial)
        mdp_states = np.array(mdp_states, dtype=np.int64)
        automaton_states = np.array(automaton_states, dtype=np.int64)
        if mdp_states.shape != (n_states,) or automaton_states.shape != (n_states,):
            raise InvalidInputError(f"mdp_states and automaton_states have shapes "
                                    f"{mdp_states.shape} and {automaton_states.shape}, "
                                    f"expected ({n_states},) each")
        n_q = monitor.automaton.n_states
        if index is None:
            index = _PairIndex(base.n_states * n_q)
            index.assign(mdp_states * n_q + automaton_states)
        start_states = np.array(start_states, dtype=np.int64)
        for array in (mdp_states, automaton_states, start_states):
            array.setflags(write=False)
        for name, value in (("base", base), ("monitor", monitor), ("mdp_states", mdp_states),
                            ("automaton_states", automaton_states),
                            ("terminal_states", terminal_states),
                            ("start_states", start_states), ("_index", index)):
            object.__setattr__(self, name, value)

    @property
    def automaton(self) -> Automaton:
        return self.monitor.automaton

    @property
    def labeller(self) -> Labeller:
        return self.monitor.labeller

    @property
    def violating(self) -> np.ndarray:
        """The product states that are violations (bad automaton state, or unsafe in the
        MDP), shape (n_states,), bool: the product's ``unsafe_states``."""
        return self.unsafe_states

    # ------------------------------------------------------------------ the index map
    def states_of(self, mdp_states: Any, automaton_states: Any) -> np.ndarray:
        """The product index of each pair, -1 where the pair is not in the (reachable)
        product.

        Parameters
        ----------
        mdp_states, automaton_states : array-like of int, shape (m,)

        Returns
        -------
        ndarray of int64, shape (m,)
        """
        s = np.asarray(mdp_states)
        q = np.asarray(automaton_states)
        if s.shape != q.shape or s.dtype.kind not in "iu" or q.dtype.kind not in "iu":
            raise InvalidInputError(f"mdp_states and automaton_states are {shown(s)} and "
                                    f"{shown(q)}, expected int arrays of one shape")
        s, q = s.astype(np.int64).ravel(), q.astype(np.int64).ravel()
        n_q = self.automaton.n_states
        inside = (s >= 0) & (s < self.base.n_states) & (q >= 0) & (q < n_q)
        out = np.full(s.shape, -1, dtype=np.int64)
        out[inside] = self._index.find(s[inside] * n_q + q[inside])
        return out.reshape(np.shape(mdp_states))

    def has_state(self, mdp_state: int, automaton_state: int) -> bool:
        """Whether ``(mdp_state, automaton_state)`` is a state of the product."""
        s = check_int(mdp_state, "mdp_state")
        q = check_int(automaton_state, "automaton_state")
        return bool(self.states_of(np.array([s]), np.array([q]))[0] >= 0)

    def state_of(self, mdp_state: int, automaton_state: int) -> int:
        """The product index of ``(mdp_state, automaton_state)``.

        Raises
        ------
        InvalidInputError
            If the pair is not in the product (unreachable from the initial pairs, or
            ``mdp_state`` terminal: entering it ends the episode).
        """
        s = check_int(mdp_state, "mdp_state")
        q = check_int(automaton_state, "automaton_state")
        index = int(self.states_of(np.array([s]), np.array([q]))[0])
        if index < 0:
            why = ("the MDP state is terminal (entering it ends the episode)"
                   if 0 <= s < len(self.terminal_states) and self.terminal_states[s]
                   else "it is unreachable from the initial pairs, or out of range")
            raise InvalidInputError(f"(mdp_state, automaton_state) == ({s}, {q}) is not a "
                                    f"state of the product: {why}; has_state() tells")
        return index

    def pair(self, index: int) -> tuple[int, int]:
        """The (MDP state, automaton state) of a product index."""
        i = check_int(index, "index", min_value=0, max_value=self.n_states - 1)
        return int(self.mdp_states[i]), int(self.automaton_states[i])

    def start(self, observation: Any, info: Any = None) -> int:
        """The product index at the start of an episode in MDP state ``observation``:
        ``state_of(observation, monitor.start(observation, info))``."""
        return self.state_of(observation, self.monitor.start(observation, info))

    def step(self, index: int, observation: Any, action: Any, next_observation: Any,
             info: Any = None) -> int:
        """The product index after a step from product state ``index``:
        ``state_of(next_observation, delta(q, label))`` (raises as :meth:`state_of` if
        the pair is not in the product, for instance after a terminal step)."""
        _, q = self.pair(index)
        return self.state_of(next_observation, self.monitor.step(
            q, observation, action, next_observation, info))

    def __repr__(self) -> str:
        return (f"ProductMDP(n_states={self.n_states}, n_actions={self.n_actions}, "
                f"base_states={self.base.n_states}, automaton_states="
                f"{self.automaton.n_states}, violating={int(self.unsafe_states.sum())})")


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concatenate([arange(b, b + c) for b, c in zip(starts, counts)])``, vectorised."""
    total = int(counts.sum())
    offsets = np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(starts, counts) + (np.arange(total) - offsets)


def product(mdp: FiniteMDP, automaton: Automaton | str, labeller: Labeller | dict, *,
            initial_states: Any = None, terminal_states: Any = None) -> ProductMDP:
    """The reachable product of ``mdp`` with a safety automaton, read through ``labeller``.

    Parameters
    ----------
    mdp : FiniteMDP
    automaton : Automaton or str
        A string is compiled (:func:`~shieldkit.specs.compile_formula`).
    labeller : Labeller or dict
        :class:`StateLabels` or :class:`TransitionLabels`; a dict proposition -> states
        becomes ``StateLabels``. Must declare every proposition of the automaton.
    initial_states : bool mask or int indices of MDP states, optional
        Where episodes may start (default: the support of ``mdp.initial``, or every state
        if it is unknown). The product's ``initial`` distribution is ``mdp.initial``
        carried to the initial pairs when known and ``initial_states`` is not given.
    terminal_states : bool mask or int indices of MDP states, optional
        States whose entry ends the episode after the automaton reads their label (see
        the module docstring).

    Returns
    -------
    ProductMDP
    """
    if not isinstance(mdp, FiniteMDP):
        raise InvalidInputError(f"mdp == {shown(mdp)}, expected a FiniteMDP")
    if isinstance(automaton, str):
        automaton = compile_formula(automaton)
    if isinstance(labeller, dict):
        labeller = StateLabels(labeller)
    monitor = Monitor(automaton, labeller)
    n, k, n_q = mdp.n_states, mdp.n_actions, automaton.n_states
    matrix = mdp.transitions
    letters = monitor.outcome_letters(mdp)
    terminal = state_set(terminal_states, n, "terminal_states")
    if initial_states is not None:
        starts = np.flatnonzero(state_set(initial_states, n, "initial_states"))
    elif mdp.initial is not None:
        starts = np.flatnonzero(mdp.initial > 0)
    else:
        starts = np.arange(n)
    if not len(starts):
        raise InvalidInputError("initial_states is empty, expected at least one state")
    table, bad = automaton.table, automaton.bad
    q0 = table[automaton.initial, monitor.initial_letters(mdp)[starts]]
    index = _PairIndex(n * n_q)
    start_ids, _ = index.assign(starts * n_q + q0)
    pair_s, pair_q = [starts.astype(np.int64)], [q0.astype(np.int64)]
    rows, cols, probs = [], [], []
    frontier = np.arange(len(starts), dtype=np.int64)
    frontier_s, frontier_q = pair_s[0], pair_q[0]
    nonempty = (np.diff(matrix.indptr) > 0).reshape(n, k)
    while len(frontier):
        violating = bad[frontier_q] | mdp.unsafe_states[frontier_s]
        # a violation is final: every action of a violating pair fails again
        dead_i, dead_a = np.nonzero(nonempty[frontier_s[violating]])
        rows.append(frontier[violating][dead_i] * k + dead_a)
        cols.append(np.full(len(dead_i), _FAIL, dtype=np.int64))
        probs.append(np.ones(len(dead_i)))
        live, live_s, live_q = (frontier[~violating], frontier_s[~violating],
                                frontier_q[~violating])
        mdp_rows = (live_s[:, None] * k + np.arange(k)).ravel()
        counts = matrix.indptr[mdp_rows + 1] - matrix.indptr[mdp_rows]
        entries = _ranges(matrix.indptr[mdp_rows], counts)
        product_rows = np.repeat((live[:, None] * k + np.arange(k)).ravel(), counts)
        q_now = np.repeat(np.repeat(live_q, k), counts)
        column = matrix.indices[entries].astype(np.int64)
        target = np.where(column == n + 1, _DONE, _FAIL)
        into = np.flatnonzero(column < n)
        s_next = column[into]
        q_next = table[q_now[into], letters[entries[into]]]
        ends = terminal[s_next]
        target[into[ends]] = np.where(bad[q_next[ends]], _FAIL, _DONE)
        stays = into[~ends]
        ids, new = index.assign(s_next[~ends] * n_q + q_next[~ends])
        target[stays] = ids
        rows.append(product_rows)
        cols.append(target)
        probs.append(matrix.data[entries])
        frontier_s, frontier_q = new // n_q, new % n_q
        frontier = index.find(new)
        pair_s.append(frontier_s)
        pair_q.append(frontier_q)
    n_pairs = index.count
    all_cols = np.concatenate(cols)
    all_cols = np.where(all_cols == _FAIL, n_pairs, np.where(all_cols == _DONE, n_pairs + 1,
                                                            all_cols))
    transitions = sp.csr_matrix((np.concatenate(probs), (np.concatenate(rows), all_cols)),
                                shape=(n_pairs * k, n_pairs + 2))
    s_of, q_of = np.concatenate(pair_s), np.concatenate(pair_q)
    initial = None
    if initial_states is None and mdp.initial is not None:
        initial = np.zeros(n_pairs)
        np.add.at(initial, start_ids, mdp.initial[starts])
    terminal.setflags(write=False)
    return ProductMDP(n_pairs, k, transitions, mdp.available[s_of],
                      bad[q_of] | mdp.unsafe_states[s_of], initial, base=mdp,
                      monitor=monitor, mdp_states=s_of, automaton_states=q_of,
                      terminal_states=terminal, start_states=starts, index=index)


def toy_text_mdp(env: Any, unsafe: OutcomePredicate | None = None, *,
                 unsafe_states: Any = None) -> tuple[FiniteMDP, np.ndarray]:
    """A Gymnasium toy-text table as a FiniteMDP that keeps its terminal states, for
    :func:`product` with ``terminal_states``.

    As :meth:`FiniteMDP.from_gymnasium`, except that a safe outcome with ``terminated``
    enters its next state instead of DONE, so that a specification can read that state's
    label; the returned mask names these states. Use the pair only with
    ``product(mdp, spec, labels, terminal_states=terminal)``: on its own the MDP would
    let the episode go on from a terminal state.

    Parameters
    ----------
    env : gymnasium.Env
        A toy-text environment (``FrozenLake-v1``, ``CliffWalking-v1``), possibly wrapped.
    unsafe : callable ``(state, action, next_state, reward) -> bool``, optional
    unsafe_states : bool mask or int indices, optional
        As for :meth:`FiniteMDP.from_gymnasium`.

    Returns
    -------
    mdp : FiniteMDP
    terminal_states : ndarray of bool, shape (n_states,)

    Raises
    ------
    InvalidInputError
        If a state is entered by a terminating and by a non-terminating outcome
        (termination belongs to the transition there, as in Taxi: not expressible).
    """
    table = TransitionTable.from_env(env)
    n, k = table.n_states, table.n_actions
    unsafe_set = state_set(unsafe_states, n, "unsafe_states")
    failed = unsafe_set[table.next_state]
    if unsafe is not None:
        failed |= table.outcomes_where(unsafe)
    ends = np.zeros(n, dtype=bool)
    goes_on: dict[int, tuple[int, int]] = {}
    ending: dict[int, tuple[int, int]] = {}
    entered = ~failed & (table.probability > 0)  # the outcomes that enter their state
    for s, a, s2, terminated in zip(table.state[entered].tolist(),
                                    table.action[entered].tolist(),
                                    table.next_state[entered].tolist(),
                                    table.terminated[entered].tolist(), strict=True):
        (ending if terminated else goes_on).setdefault(s2, (s, a))
    rows = table.state * k + table.action
    cols = np.where(failed, n, table.next_state)
    probs = table.probability
    for s2, (s, a) in ending.items():
        if s2 in goes_on:
            raise InvalidInputError(
                f"state {s2} is entered both by a terminating outcome (from state {s}, "
                f"action {a}) and by a non-terminating one (from {goes_on[s2]}): "
                f"termination is not a property of the state here")
        ends[s2] = True
    initial = table.initial
    mdp = FiniteMDP.from_outcomes(n, k, rows, cols, probs, unsafe_states=unsafe_set,
                                  initial=initial)
    ends.setflags(write=False)
    return mdp, ends
