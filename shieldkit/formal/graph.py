"""Qualitative safety of a finite MDP by graph search: no probabilities, only supports.

For every state, :func:`failure_distance` gives the number of steps in which failure can
no longer be ruled out whatever the agent does: ``D(s) = k`` when every available action
of ``s`` has a positive-probability path to FAIL of at most ``k`` steps, and not all of
them of fewer. ``D(s) = inf`` is the *winning region* (Alshiekh et al., AAAI 2018): from
there the agent can avoid the unsafe set forever with certainty, by always choosing an
action whose every outcome stays in the region. It is also exactly the set where the
least probability of ever failing is 0, and ``D(s) > H`` exactly where it is 0 within H
steps: the value iteration of :mod:`shieldkit.formal.analysis` skips those states.

Vectorised by layers (one numpy pass per distance, no loop over states); linear in the
number of outcomes overall.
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
    """For each state s', the rows (s, a) that reach it with positive probability."""
    n = mdp.n_states
    support = mdp.transitions[:, :n]
    return sp.csr_matrix((np.ones(support.nnz, dtype=np.int8), support.indices,
                          support.indptr), shape=support.shape).T.tocsr()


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
    n, k = mdp.n_states, mdp.n_actions
    available = mdp.available.reshape(-1)
    row_dist = np.full(n * k, NEVER, dtype=np.int64)
    state_dist = np.full(n, NEVER, dtype=np.int64)
    unhit = mdp.available.sum(axis=1).astype(np.int64)  # available rows not yet hit
    reverse = _state_to_rows(mdp)
    fail_mass = mdp.transitions[:, mdp.fail].toarray().ravel()
    hit = np.flatnonzero((fail_mass > 0) & available)
    layer = 1
    limit = NEVER if max_distance is None else int(max_distance)
    while len(hit) and layer <= limit:
        row_dist[hit] = layer
        owners = hit // k
        unhit -= np.bincount(owners, minlength=n)
        reached = np.unique(owners)
        reached = reached[(unhit[reached] == 0) & (state_dist[reached] == NEVER)]
        state_dist[reached] = layer
        layer += 1
        if not len(reached):
            break
        rows = np.unique(reverse[reached].indices)
        hit = rows[(row_dist[rows] == NEVER) & available[rows]]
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
    region = winning_region(mdp) if region is None else region
    k = mdp.n_actions
    available = mdp.available.reshape(-1)
    reverse = _state_to_rows(mdp)
    done_mass = mdp.transitions[:, mdp.done].toarray().ravel()
    escapes = region.copy()
    frontier = np.flatnonzero(region)
    first = np.unique(np.flatnonzero((done_mass > 0) & available) // k)
    new = first[~escapes[first] & ~mdp.unsafe_states[first]]
    escapes[new] = True
    frontier = np.concatenate([frontier, new])
    while len(frontier):
        rows = np.unique(reverse[frontier].indices)
        owners = np.unique(rows[available[rows]] // k)
        new = owners[~escapes[owners] & ~mdp.unsafe_states[owners]]
        escapes[new] = True
        frontier = new
    return ~escapes
