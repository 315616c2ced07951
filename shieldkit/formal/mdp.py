"""A finite Markov decision process with unsafe states and unsafe transitions.

:class:`FiniteMDP` stores the transition probabilities of every (state, action) as one
sparse matrix (scipy.sparse CSR) of shape ``(n_states * n_actions, n_states + 2)``: row
``s * n_actions + a`` is the distribution of the outcome of taking ``a`` in ``s``. The two
extra columns are sinks that end the analysis:

- ``FAIL`` (column ``n_states``): the outcome is unsafe. An *unsafe transition* goes
  there (Gymnasium's Cliff Walking sends a fall straight back to the start: the fall is a
  transition, not a state), and so does entering an unsafe state;
- ``DONE`` (column ``n_states + 1``): the episode ends safely (``terminated`` in a
  Gymnasium table, the goal).

So "reaching the unsafe set" is "reaching FAIL", and every safety question below is a
reachability question on this matrix. Builders: :meth:`FiniteMDP.from_arrays`,
:meth:`FiniteMDP.from_outcomes`, :meth:`FiniteMDP.from_gymnasium`,
:meth:`FiniteMDP.from_cliff_grid`; collected transitions give counts instead
(:class:`shieldkit.formal.learned.TransitionCounts`).

**Sets of states** (``unsafe_states``, ``terminal_states``) are given explicitly in one of
two forms: a bool mask of shape (n_states,) (a numpy array of dtype bool, or a list of
Python bools), or integer state indices in ``[0, n_states)``, each at most once. An
integer array is always read as indices, never as a 0/1 mask: ``[1, 0, 0, 1]`` repeats
index 0 and is rejected, with a hint to pass ``np.asarray(mask, dtype=bool)``. Floats,
repeats, out-of-range indices and mixed bools and ints are rejected too. Every bad input
of every builder raises :class:`~shieldkit.errors.InvalidInputError` naming the
argument, the value and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from shieldkit._validation import check_int
from shieldkit.envs.transition_table import OutcomePredicate, TransitionTable
from shieldkit.errors import InvalidInputError
from shieldkit.formal._inputs import (
    as_array,
    bool_array,
    mixes_bools,
    number_array,
    shown,
    state_set,
)

#: How far a row's probabilities may sum from 1 (float tables, such as FrozenLake's 1/3).
ROW_SUM_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class FiniteMDP:
    """A finite MDP whose outcomes can be unsafe, with sinks for failure and episode end.

    Build one with :meth:`from_arrays`, :meth:`from_gymnasium` or :meth:`from_cliff_grid`;
    the analysis is in :mod:`shieldkit.formal.analysis` (``reach_probability``, the
    winning region).

    Attributes
    ----------
    n_states, n_actions : int
    transitions : scipy.sparse.csr_matrix of shape (n_states * n_actions, n_states + 2)
        Row ``s * n_actions + a``: P(outcome | s, a) over the states, then FAIL, then DONE.
        Every row sums to 1 (within 1e-9), or is empty for an action that does not exist
        in that state.
    available : ndarray of bool, shape (n_states, n_actions)
        Actions the agent may take; the analysis assumes later steps choose among these.
    unsafe_states : ndarray of bool, shape (n_states,)
        Entering one of these is failure (its transitions are routed to FAIL).
    initial : ndarray of shape (n_states,) or None
        The initial state distribution, if known (for episode-wide guarantees).
    """

    n_states: int
    n_actions: int
    transitions: sp.csr_matrix = field(repr=False)
    available: np.ndarray = field(repr=False)
    unsafe_states: np.ndarray = field(repr=False)
    initial: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        n, k = check_int(self.n_states, "n_states", min_value=1), check_int(
            self.n_actions, "n_actions", min_value=1)
        matrix = self.transitions
        if not sp.issparse(matrix) or matrix.shape != (n * k, n + 2):
            raise InvalidInputError(
                f"transitions has shape {getattr(matrix, 'shape', None)}, expected a sparse "
                f"({n * k}, {n + 2}) matrix (rows s * n_actions + a; states, FAIL, DONE)")
        matrix = sp.csr_matrix(matrix, dtype=np.float64)
        matrix.sum_duplicates()
        if matrix.nnz:
            bad = np.flatnonzero(~(np.isfinite(matrix.data) & (matrix.data >= 0)))
            if len(bad):
                raise InvalidInputError(f"transitions holds {matrix.data[bad[0]]!r}, expected "
                                        f"finite probabilities >= 0")
        unsafe = state_set(self.unsafe_states, n, "unsafe_states")
        available = bool_array(self.available, (n, k), "available")
        if unsafe.any():
            # Entering an unsafe state is failure: its column's mass goes to FAIL.
            coo = matrix.tocoo()
            cols = coo.col.copy()
            to_state = cols < n
            into = np.zeros(len(cols), dtype=bool)
            into[to_state] = unsafe[cols[to_state]]
            cols[into] = n
            matrix = sp.csr_matrix((coo.data, (coo.row, cols)), shape=matrix.shape)
            matrix.sum_duplicates()
        matrix.sort_indices()
        sums = np.asarray(matrix.sum(axis=1)).ravel()
        empty = np.diff(matrix.indptr) == 0
        bad = np.flatnonzero(~empty & (np.abs(sums - 1.0) > ROW_SUM_TOLERANCE))
        if len(bad):
            s, a = divmod(int(bad[0]), k)
            raise InvalidInputError(f"the outcome probabilities of state {s}, action {a} sum "
                                    f"to {sums[bad[0]]!r}, expected 1")
        available = available & ~empty.reshape(n, k)
        stuck = np.flatnonzero(~available.any(axis=1))
        if len(stuck):
            raise InvalidInputError(
                f"state {int(stuck[0])} has no available action with outcomes; give a "
                f"terminal state a self-loop or route its outcomes to DONE")
        initial = self.initial
        if initial is not None:
            initial = as_array(initial, "initial")
            if initial.dtype.kind not in "iuf" or mixes_bools(self.initial):
                raise InvalidInputError(f"initial == {shown(self.initial)} (dtype "
                                        f"{initial.dtype}), expected {n} probabilities")
            initial = initial.astype(np.float64)
            if (initial.shape != (n,) or not np.isfinite(initial).all() or initial.min() < 0
                    or abs(initial.sum() - 1) > 1e-9):
                raise InvalidInputError(
                    f"initial == {initial.tolist()!r}, expected a distribution over the {n} "
                    f"states (shape ({n},), entries >= 0 summing to 1)")
            initial.setflags(write=False)
        for array in (available, unsafe):
            array.setflags(write=False)
        object.__setattr__(self, "transitions", matrix)
        object.__setattr__(self, "available", available)
        object.__setattr__(self, "unsafe_states", unsafe)
        object.__setattr__(self, "initial", initial)

    # ------------------------------------------------------------------ columns
    @property
    def fail(self) -> int:
        """Column of the failure sink."""
        return self.n_states

    @property
    def done(self) -> int:
        """Column of the safe episode-end sink."""
        return self.n_states + 1

    def row(self, state: int, action: int) -> int:
        """The transitions' row of (state, action)."""
        return state * self.n_actions + action

    def successors(self, state: int, action: int) -> dict[int, float]:
        """P(outcome | state, action) as ``{column: probability}`` (FAIL and DONE included)."""
        matrix, r = self.transitions, self.row(state, action)
        start, stop = matrix.indptr[r], matrix.indptr[r + 1]
        return dict(zip(matrix.indices[start:stop].tolist(),
                        matrix.data[start:stop].tolist(), strict=True))

    # ------------------------------------------------------------------ analysis
    def reach_probability(self, horizon: int | None = None, *, tol: float = 1e-10
                          ) -> np.ndarray:
        """The least probability of reaching the unsafe set within ``horizon`` steps after
        taking each action (the action is step 1; None: ever, an upper bound within
        ``tol``), shape (n_states, n_actions). See :func:`shieldkit.formal.analyse`."""
        from shieldkit.formal.analysis import reach_probability

        return reach_probability(self, horizon, tol=tol)

    def winning_region(self) -> np.ndarray:
        """The states from which the unsafe set can be avoided forever with certainty,
        shape (n_states,), bool. See :func:`shieldkit.formal.graph.winning_region`."""
        from shieldkit.formal.graph import winning_region

        return winning_region(self)

    def one_step_risk(self) -> np.ndarray:
        """P(the next outcome is unsafe | s, a), shape (n_states, n_actions)."""
        return self.transitions[:, self.fail].toarray().reshape(self.n_states, self.n_actions)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_outcomes(cls, n_states: int, n_actions: int, rows: Any, cols: Any, probs: Any,
                      *, unsafe_states: Any = None, available: Any = None,
                      initial: Any = None) -> FiniteMDP:
        """From outcome triples: ``rows[i] = s * n_actions + a``, ``cols[i]`` a state, or
        ``n_states`` (FAIL) or ``n_states + 1`` (DONE), ``probs[i]`` its probability.
        Outcomes into an unsafe state are routed to FAIL. Repeated triples add up.

        Parameters
        ----------
        n_states, n_actions : int >= 1
        rows : array-like of int of shape (m,), in [0, n_states * n_actions)
        cols : array-like of int of shape (m,), in [0, n_states + 1]
        probs : array-like of float of shape (m,), finite and >= 0
        unsafe_states : bool mask of shape (n_states,) or int state indices, optional
            See the module docstring: an int array is always indices.
        available : array-like of bool of shape (n_states, n_actions), optional
        initial : array-like of shape (n_states,), optional
            A distribution.
        """
        n, k = check_int(n_states, "n_states", min_value=1), check_int(
            n_actions, "n_actions", min_value=1)
        rows = number_array(rows, "rows", "iu", "integer rows s * n_actions + a")
        cols = number_array(cols, "cols", "iu", "integer outcome columns")
        probs = number_array(probs, "probs", "iuf", "probabilities").astype(np.float64)
        if not len(rows) == len(cols) == len(probs):
            raise InvalidInputError(f"rows, cols and probs have lengths {len(rows)}, "
                                    f"{len(cols)} and {len(probs)}, expected one length")
        unsafe = state_set(unsafe_states, n, "unsafe_states")
        if len(rows) and (rows.min() < 0 or rows.max() >= n * k):
            bad = int(rows[(rows < 0) | (rows >= n * k)][0])
            raise InvalidInputError(f"rows contains {bad}, expected rows s * n_actions + a "
                                    f"in [0, {n * k}) ({n} states x {k} actions)")
        if len(cols) and (cols.min() < 0 or cols.max() > n + 1):
            bad = int(cols[(cols < 0) | (cols > n + 1)][0])
            raise InvalidInputError(f"cols contains {bad}, expected outcome columns in "
                                    f"[0, {n + 1}] (states, then FAIL {n}, then DONE {n + 1})")
        if not (np.isfinite(probs) & (probs >= 0)).all():
            value = float(probs[~(np.isfinite(probs) & (probs >= 0))][0])
            raise InvalidInputError(f"probs contains {value!r}, expected finite probabilities "
                                    f">= 0")
        rows, cols = rows.astype(np.int64), cols.astype(np.int64)
        into_unsafe = np.zeros(len(cols), dtype=bool)
        states = cols < n
        into_unsafe[states] = unsafe[cols[states]]
        cols = np.where(into_unsafe, n, cols)
        matrix = sp.csr_matrix((probs, (rows, cols)), shape=(n * k, n + 2))
        available = (np.ones((n, k), dtype=bool) if available is None
                     else bool_array(available, (n, k), "available"))
        return cls(n, k, matrix, available, unsafe, initial)

    @classmethod
    def from_arrays(cls, transitions: Any, unsafe_states: Any = None, *,
                    unsafe_transitions: Any = None, terminal_states: Any = None,
                    available: Any = None, initial: Any = None) -> FiniteMDP:
        """From dense or sparse probability arrays.

        Parameters
        ----------
        transitions : array-like of shape (n_states, n_actions, n_states), or a scipy
            sparse matrix of shape (n_states * n_actions, n_states)
            P(s' | s, a).
        unsafe_states : bool mask of shape (n_states,) or int state indices, optional
            Entering one of these is failure (an int array is always indices).
        unsafe_transitions : array-like of bool of the shape of ``transitions``, optional
            Outcomes that are unsafe themselves (a fall that returns to the start); for
            sparse transitions a sparse or dense bool matrix of their shape.
        terminal_states : bool mask of shape (n_states,) or int state indices, optional
            Entering one of these (if not unsafe) ends the episode safely.
        available, initial : optional
            See the class attributes.
        """
        if sp.issparse(transitions):
            matrix = sp.coo_matrix(transitions)
            n = matrix.shape[1]
            if n == 0 or matrix.shape[0] == 0 or matrix.shape[0] % n:
                raise InvalidInputError(f"sparse transitions have shape {matrix.shape}, "
                                        f"expected (n_states * n_actions, n_states)")
            k = matrix.shape[0] // n
            rows, cols, probs = matrix.row, matrix.col, matrix.data
            flags = None
            if unsafe_transitions is not None:
                given = (unsafe_transitions if sp.issparse(unsafe_transitions)
                         else bool_array(unsafe_transitions, matrix.shape,
                                         "unsafe_transitions"))
                if given.dtype != np.bool_:
                    raise InvalidInputError(f"unsafe_transitions has dtype {given.dtype}, "
                                            f"expected bool")
                flag_matrix = sp.csr_matrix(given, dtype=bool)
                if flag_matrix.shape != matrix.shape:
                    raise InvalidInputError(f"unsafe_transitions has shape "
                                            f"{flag_matrix.shape}, expected {matrix.shape} "
                                            f"(that of transitions)")
                flags = np.asarray(flag_matrix[rows, cols]).ravel()
        else:
            dense = as_array(transitions, "transitions")
            if dense.dtype.kind not in "iuf":
                raise InvalidInputError(f"transitions has dtype {dense.dtype}, expected "
                                        f"probabilities (float)")
            dense = dense.astype(np.float64)
            if (dense.ndim != 3 or dense.shape[0] != dense.shape[2] or dense.shape[0] == 0
                    or dense.shape[1] == 0):
                raise InvalidInputError(f"transitions has shape {dense.shape}, expected "
                                        f"(n_states, n_actions, n_states), both >= 1")
            n, k = dense.shape[0], dense.shape[1]
            s, a, s2 = np.nonzero(dense)
            rows, cols, probs = s * k + a, s2, dense[s, a, s2]
            flags = None
            if unsafe_transitions is not None:
                flag_array = bool_array(unsafe_transitions, dense.shape, "unsafe_transitions")
                flags = flag_array[s, a, s2]
        invalid = ~(np.isfinite(probs) & (probs >= 0))
        if invalid.any():
            raise InvalidInputError(f"transitions holds {float(probs[invalid][0])!r}, expected "
                                    f"finite probabilities >= 0")
        unsafe = state_set(unsafe_states, n, "unsafe_states")
        cols = np.asarray(cols, dtype=np.int64)
        if flags is not None:
            cols = np.where(flags, n, cols)
        if terminal_states is not None:
            terminal = state_set(terminal_states, n, "terminal_states")
            to_state = cols < n
            ends = np.zeros(len(cols), dtype=bool)
            ends[to_state] = terminal[cols[to_state]] & ~unsafe[cols[to_state]]
            cols = np.where(ends, n + 1, cols)
        return cls.from_outcomes(n, k, rows, cols, probs, unsafe_states=unsafe,
                                 available=available, initial=initial)

    @classmethod
    def from_gymnasium(cls, env: Any, unsafe: OutcomePredicate | None = None, *,
                       unsafe_states: Any = None) -> FiniteMDP:
        """From a Gymnasium toy-text table ``env.unwrapped.P`` (``CliffWalking-v1``,
        ``FrozenLake-v1``, ``Taxi-v3``, possibly wrapped).

        The table is read and checked by
        :class:`~shieldkit.envs.transition_table.TransitionTable` (the reader
        :class:`~shieldkit.envs.transition_table.TransitionTableModel` uses too). The
        table's ``terminated`` flag of a safe outcome ends the episode (DONE); the
        initial distribution is ``env.unwrapped.initial_state_distrib`` (which
        Gymnasium's toy-text environments have), else None.

        Parameters
        ----------
        env : gymnasium.Env
            A toy-text environment, possibly wrapped.
        unsafe : callable ``(state, action, next_state, reward) -> bool``, optional
            Which outcomes are unsafe (for example
            :func:`~shieldkit.envs.transition_table.cliff_fall` or
            :func:`~shieldkit.envs.transition_table.frozen_lake_holes`).
        unsafe_states : array-like of bool or int, optional
            States whose entry is failure: a bool mask of length ``n_states`` or
            integer state indices (as in :meth:`from_arrays`).

        Returns
        -------
        FiniteMDP
        """
        table = TransitionTable.from_env(env)
        if unsafe is not None and not callable(unsafe):
            raise InvalidInputError(f"unsafe == {unsafe!r}, must be a callable "
                                    f"(state, action, next_state, reward) -> bool")
        n, k = table.n_states, table.n_actions
        unsafe_set = state_set(unsafe_states, n, "unsafe_states")
        fail = unsafe_set[table.next_state]  # entering an unsafe state: failure
        if unsafe is not None:
            fail |= table.outcomes_where(unsafe)
        cols = np.where(fail, n, np.where(table.terminated, n + 1, table.next_state))
        return cls.from_outcomes(n, k, table.state * k + table.action, cols,
                                 table.probability, unsafe_states=unsafe_set,
                                 initial=table.initial)

    @classmethod
    def from_cliff_grid(cls, grid: Any) -> FiniteMDP:
        """From shieldkit's :class:`~shieldkit.envs.CliffGrid` (deterministic): a fall is
        an unsafe transition, the goal ends the episode, off-grid moves of a ``"blocked"``
        grid are unavailable (executed anyway, they stay)."""
        from shieldkit.envs.cliff_walking import CliffGrid

        if not isinstance(grid, CliffGrid):
            raise InvalidInputError(f"grid == {shown(grid)}, must be a "
                                    f"shieldkit.envs.CliffGrid (for example CliffGrid(12, 4))")
        n, k = grid.n_cells, 4
        cols = np.where(grid.unsafe, n, np.where(grid.terminal, n + 1, grid.next_cell))
        rows = np.arange(n * k)
        initial = np.zeros(n)
        initial[grid.start] = 1.0
        return cls.from_outcomes(n, k, rows, cols.reshape(-1), np.ones(n * k),
                                 available=grid.available, initial=initial)

    def __repr__(self) -> str:
        return (f"FiniteMDP(n_states={self.n_states}, n_actions={self.n_actions}, "
                f"outcomes={self.transitions.nnz}, unsafe_states="
                f"{int(self.unsafe_states.sum())})")
