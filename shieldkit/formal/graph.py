"""Qualitative safety of a finite MDP by graph search: no probabilities, only supports.

For every state, :func:`failure_distance` gives the number of steps in which failure can
no longer be ruled out whatever the agent does: ``D(s) = k`` when every available action
of ``s`` has a positive-probability path to FAIL of at most ``k`` steps, and not all of
them of fewer. ``D(s) = inf`` is the *winning region* (Alshiekh et al., AAAI 2018): from
there the agent can avoid the unsafe set forever with certainty, by always choosing an
action whose every outcome stays in the region. It is also exactly the set where the
least probability of ever failing is 0, and ``D(s) > H`` exactly where it is 0 within H
steps: the value iteration of :mod:`shieldkit.formal.analysis` skips those states.

Vectorised by layers on one transpose of the transitions (numpy passes over each layer's
rows, no loop over states): linear in the number of outcomes overall, up to sorting each
layer's new rows. A probability stored as an explicit 0 is no outcome.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.sparse as sp

if TYPE_CHECKING:
    from shieldkit.formal.mdp import FiniteMDP

#: The distance of a state from which failure can be avoided forever.
NEVER = np.iinfo(np.int64).max


class Distances(NamedTuple):
    """Result of :func:`failure_distance`.

    Attributes
    ----------
    state : ndarray of int64, shape (n_states,)
        D(s); :data:`NEVER` in the winning region.
    row : ndarray of int64, shape (n_states * n_actions,)
        For each (s, a): the fewest steps, this one included, in which a positive-
        probability path from (s, a) reaches FAIL if every later step is chosen as safely
        as possible; NEVER when it can be avoided forever, and for unavailable actions.
    """

    state: np.ndarray
    row: np.ndarray


def _state_to_rows(mdp: FiniteMDP) -> sp.csr_matrix:
    """For each column c (a state, then FAIL and DONE), the rows (s, a) that reach it with
    positive probability (explicitly stored zeros are no outcome), shape
    (n_states + 2, n_states * n_actions), ascending in each row."""
    matrix = mdp.transitions
    indptr, indices = matrix.indptr, matrix.indices
    if matrix.nnz and not matrix.data.all():
        keep = matrix.data != 0
        owners = np.repeat(np.arange(matrix.shape[0]), np.diff(indptr))[keep]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(owners,
                                                            minlength=matrix.shape[0]))])
        indices = indices[keep]
    support = sp.csr_matrix((np.ones(len(indices), dtype=np.int8), indices, indptr),
                            shape=matrix.shape)
    return support.T.tocsr()  # one counting-sort transpose (scipy's csr_tocsc)


def _distinct(values: np.ndarray) -> np.ndarray:
    """The distinct values, ascending (sort and compare neighbours: numpy's ``unique``
    hashes and is several times slower on these index arrays)."""
    if len(values) < 2:
        return values
    values = np.sort(values)
    keep = np.empty(len(values), dtype=bool)
    keep[0] = True
    np.not_equal(values[1:], values[:-1], out=keep[1:])
    return values[keep]


def failure_distance(mdp: FiniteMDP, max_distance: int | None = None) -> Distances:
    """D(s) for every state and its per-action counterpart (see the module docstring).

    Parameters
    ----------
    mdp : FiniteMDP
    max_distance : int, optional
        Stop after this many layers: larger distances are reported as NEVER (enough for
        a horizon-H analysis with ``max_distance = H``).

    Returns
    -------
    Distances
    """
    return _failure_distance(mdp, max_distance, _state_to_rows(mdp))


def _failure_distance(mdp: FiniteMDP, max_distance: int | None,
                      reverse: sp.csr_matrix) -> Distances:
    """:func:`failure_distance` on the precomputed ``_state_to_rows(mdp)``."""
    n, k = mdp.n_states, mdp.n_actions
    available = mdp.available.reshape(-1)
    row_dist = np.full(n * k, NEVER, dtype=np.int64)
    state_dist = np.full(n, NEVER, dtype=np.int64)
    unhit = mdp.available.sum(axis=1).astype(np.int64)  # available rows not yet hit
    hit = reverse[mdp.fail].indices  # rows with an outcome into FAIL, ascending
    hit = hit[available[hit]].astype(np.int64)
    layer = 1
    limit = NEVER if max_distance is None else int(max_distance)
    while len(hit) and layer <= limit:
        row_dist[hit] = layer
        owners = hit // k  # ascending, as hit is: count each owner's rows by runs
        first = np.empty(len(owners), dtype=bool)
        first[0] = True
        np.not_equal(owners[1:], owners[:-1], out=first[1:])
        starts = np.flatnonzero(first)
        owners = owners[starts]
        unhit[owners] -= np.diff(np.append(starts, len(hit)))
        reached = owners[(unhit[owners] == 0) & (state_dist[owners] == NEVER)]
        state_dist[reached] = layer
        layer += 1
        if not len(reached):
            break
        rows = reverse[reached].indices
        hit = _distinct(rows[(row_dist[rows] == NEVER) & available[rows]]).astype(np.int64)
    return Distances(state_dist, row_dist)


def winning_region(mdp: FiniteMDP) -> np.ndarray:
    """The states from which the agent can avoid the unsafe set forever with certainty,
    shape (n_states,), bool (the unsafe states themselves are never in it)."""
    return (failure_distance(mdp).state == NEVER) & ~mdp.unsafe_states


def winning_actions(mdp: FiniteMDP, region: np.ndarray | None = None) -> np.ndarray:
    """The actions that keep the agent in the winning region with certainty: available,
    no outcome into FAIL, and every state outcome inside the region (DONE is fine).

    Returns
    -------
    ndarray of bool, shape (n_states, n_actions)
        All False outside the region.
    """
    region = winning_region(mdp) if region is None else region
    n = mdp.n_states
    matrix = mdp.transitions
    outside = np.concatenate([~region, [True, False]])  # FAIL is outside, DONE inside
    leaves = (matrix @ outside.astype(np.float64)) > 0
    keeps = ~leaves.reshape(n, mdp.n_actions) & mdp.available
    return keeps & region[:, None]


def certain_failure(mdp: FiniteMDP, region: np.ndarray | None = None) -> np.ndarray:
    """The states from which every behaviour fails with probability 1: no path reaches the
    winning region or the end of the episode (DONE). Shape (n_states,), bool."""
    reverse = _state_to_rows(mdp)
    if region is None:
        region = (_failure_distance(mdp, None, reverse).state == NEVER) & ~mdp.unsafe_states
    return _certain_failure(mdp, region, reverse)


def _certain_failure(mdp: FiniteMDP, region: np.ndarray,
                     reverse: sp.csr_matrix) -> np.ndarray:
    """:func:`certain_failure` on the precomputed ``_state_to_rows(mdp)``."""
    k = mdp.n_actions
    available = mdp.available.reshape(-1)
    blocked = mdp.unsafe_states
    escapes = np.asarray(region, dtype=bool).copy()
    ends = reverse[mdp.done].indices  # rows with an outcome into DONE
    first = _distinct(ends[available[ends]] // k)
    new = first[~escapes[first] & ~blocked[first]]
    escapes[new] = True
    frontier = np.concatenate([np.flatnonzero(region), new])
    while len(frontier):
        rows = reverse[frontier].indices
        owners = rows[available[rows]] // k
        new = _distinct(owners[~escapes[owners] & ~blocked[owners]])
        escapes[new] = True
        frontier = new
    return ~escapes
