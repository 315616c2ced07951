"""The bridge to the Storm probabilistic model checker (optional: ``shieldkit[storm]``).

Storm (https://www.stormchecker.org) checks the same quantities as
:mod:`shieldkit.formal.analysis` by its own algorithms, so it is the independent
reference that the formal analysis is tested against. ``stormpy`` is imported inside the
functions only: ``import shieldkit.formal`` never needs it, and a call without it raises
``ImportError`` with the install hint.

The encoding (:func:`to_stormpy`) of a :class:`~shieldkit.formal.FiniteMDP` with ``n``
states is an explicit Storm MDP with ``n + 2`` states:

- states ``0 .. n-1`` are the MDP's states, with one choice per *available* action in
  increasing action order (unavailable actions are omitted, so Storm's minimum ranges
  over exactly the actions :func:`~shieldkit.formal.analyse` minimises over; their rows
  still get a value from :func:`storm_reach_probability`). Choice labels ``"a0"``,
  ``"a1"``, ... name the action; :func:`storm_choices` maps each choice to its row;
- state ``n`` is the FAIL sink, labelled ``"unsafe"``, with a self-loop (the unsafe
  states are labelled ``"unsafe"`` too);
- state ``n + 1`` is the DONE sink, with a self-loop (safe forever, value 0);
- ``"init"`` labels the states of positive initial probability (``mdp.initial``), else
  state 0.

Which Storm property is which shieldkit quantity (``v_k`` and ``q_k`` as in
:mod:`shieldkit.formal.analysis`): on this encoding, Storm's ``Pmin=? [F<=k "unsafe"]``
satisfies ``x_0 = 0`` off the target, ``x_k(s) = min_a (P(FAIL | s, a) +
sum_s' P(s' | s, a) x_{k-1}(s'))``, which is ``v_k``. So, for a horizon ``H``:

- ``analyse(mdp, H).state_risk == Pmin=? [F<=H "unsafe"]`` (:func:`storm_state_risk`);
- ``analyse(mdp, H).action_risk == P @ Pmin=? [F<=H-1 "unsafe"]`` over the columns
  states, FAIL (value 1), DONE (value 0): the action is step 1 and the successors have
  H - 1 steps left (:func:`storm_reach_probability`);
- ``H = None``: ``Pmin=? [F "unsafe"]`` with Storm's sound solver at a relative
  precision of 1e-12, expanded by the same one step;
- ``winning_region(mdp)`` is Storm's prob0 set of ``Pmin=? [F "unsafe"]`` and
  ``certain_failure(mdp)`` its prob1 set (:func:`storm_prob01`).

Finite-horizon values are not a tolerance-based iteration in Storm: they are H exact
multiply-min steps (agreement with shieldkit is at the level of rounding, about 1e-16).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit._validation import check_int, check_positive_float
from shieldkit.errors import InvalidInputError

if TYPE_CHECKING:
    from shieldkit.formal.mdp import FiniteMDP

INSTALL_HINT = "pip install 'shieldkit[storm]'"
#: Relative precision of Storm's sound solver for unbounded properties.
PRECISION = 1e-12


def _stormpy() -> Any:
    try:
        import stormpy
        import stormpy.analysis
        import stormpy.datastructures
        import stormpy.environments
        import stormpy.models
    except ImportError as exc:
        raise ImportError(f"shieldkit.formal.storm needs Storm's Python API: "
                          f"{INSTALL_HINT}") from exc
    return stormpy


def _choice_rows(mdp: FiniteMDP) -> np.ndarray:
    """The FiniteMDP rows of the state choices, in Storm's order (ascending)."""
    return np.flatnonzero(mdp.available.reshape(-1))


def storm_choices(mdp: FiniteMDP) -> np.ndarray:
    """The FiniteMDP row (``s * n_actions + a``) of every choice of :func:`to_stormpy`'s
    model, -1 for the self-loops of the FAIL and DONE sinks (the last two choices).

    Returns
    -------
    ndarray of int64, shape (n_available + 2,)
        ``n_available = mdp.available.sum()``.
    """
    return np.concatenate([_choice_rows(mdp), [-1, -1]]).astype(np.int64)


def to_stormpy(mdp: FiniteMDP) -> Any:
    """The MDP as a ``stormpy.models.SparseMdp`` (double precision), encoded as the module
    docstring says.

    Parameters
    ----------
    mdp : FiniteMDP

    Returns
    -------
    stormpy.models.SparseMdp
        ``n_states + 2`` states, ``mdp.available.sum() + 2`` choices, labels ``"init"``,
        ``"unsafe"`` (states) and ``"a0"``, ``"a1"``, ... (choices).
    """
    stormpy = _stormpy()
    ds, sm = stormpy.datastructures, stormpy.models
    n, k = mdp.n_states, mdp.n_actions
    fail, done = mdp.fail, mdp.done
    rows = _choice_rows(mdp)
    block = mdp.transitions[rows].tocsr()
    block.eliminate_zeros()  # Storm would keep explicit zeros as transitions
    block.sort_indices()
    n_rows = len(rows)
    counts = np.diff(block.indptr)
    entry_rows = np.concatenate([np.repeat(np.arange(n_rows), counts), [n_rows, n_rows + 1]])
    entry_cols = np.concatenate([block.indices, [fail, done]])
    entry_vals = np.concatenate([block.data, [1.0, 1.0]])
    per_state = mdp.available.sum(axis=1)
    groups = np.concatenate([[0], np.cumsum(per_state)[:-1], [n_rows, n_rows + 1]])
    builder = ds.SparseMatrixBuilder[float](
        rows=n_rows + 2, columns=n + 2, entries=len(entry_vals), force_dimensions=True,
        has_custom_row_grouping=True, row_groups=n + 2)
    builder.add_next_values(entry_rows.tolist(), entry_cols.tolist(), entry_vals.tolist(),
                            groups.astype(np.int64).tolist())
    matrix = builder.build()

    states = n + 2
    labeling = sm.StateLabeling(states)
    labeling.add_label("init")
    labeling.add_label("unsafe")
    unsafe = np.concatenate([np.flatnonzero(mdp.unsafe_states), [fail]])
    labeling.set_states("unsafe", ds.BitVector(states, unsafe.tolist()))
    initial = [0] if mdp.initial is None else np.flatnonzero(mdp.initial > 0).tolist()
    labeling.set_states("init", ds.BitVector(states, initial))

    n_choices = n_rows + 2
    choice_labeling = sm.ChoiceLabeling(n_choices)
    actions = rows % k
    for a in range(k):
        choice_labeling.add_label(f"a{a}")
        choice_labeling.set_choices(f"a{a}", ds.BitVector(
            n_choices, np.flatnonzero(actions == a).tolist()))
    components = sm.SparseModelComponents(transition_matrix=matrix, state_labeling=labeling)
    components.choice_labeling = choice_labeling
    return sm.SparseMdp(components)


def sound_environment(precision: float = PRECISION) -> Any:
    """Storm's sound solver environment (its default method for double models) at
    ``precision`` (relative), for unbounded properties."""
    stormpy = _stormpy()
    precision = check_positive_float(precision, "precision")
    env = stormpy.environments.sound()
    env.solver().min_max().precision = stormpy.Rational(repr(precision))
    return env


def _formula(horizon: int | None) -> str:
    bound = "" if horizon is None else f"<={horizon}"
    return f'Pmin=? [F{bound} "unsafe"]'


def storm_values(mdp: FiniteMDP, steps: int | None, *, model: Any = None,
                 precision: float = PRECISION) -> np.ndarray:
    """Storm's ``Pmin=? [F<=steps "unsafe"]`` (``steps=None``: ``F "unsafe"``, sound at
    ``precision``) on every state of the encoding.

    Parameters
    ----------
    mdp : FiniteMDP
    steps : int >= 0 or None
    model : stormpy.models.SparseMdp, optional
        ``to_stormpy(mdp)``, if already built (it is built otherwise).
    precision : float
        Relative precision of the unbounded check.

    Returns
    -------
    ndarray of float64, shape (n_states + 2,)
        The states, then FAIL (1.0) and DONE (0.0).
    """
    stormpy = _stormpy()
    if steps is not None:
        steps = check_int(steps, "steps", min_value=0)
    model = to_stormpy(mdp) if model is None else model
    prop = stormpy.parse_properties(_formula(steps))[0]
    env = sound_environment(precision) if steps is None else None
    result = (stormpy.model_checking(model, prop) if env is None
              else stormpy.model_checking(model, prop, environment=env))
    return np.asarray(result.get_value_vector(), dtype=np.float64)


def _check_horizon(horizon: int | None) -> int | None:
    return None if horizon is None else check_int(horizon, "horizon", min_value=1)


def storm_state_risk(mdp: FiniteMDP, horizon: int | None = None, *, model: Any = None,
                     precision: float = PRECISION) -> np.ndarray:
    """Storm's counterpart of ``analyse(mdp, horizon).state_risk``: ``Pmin=? [F<=horizon
    "unsafe"]`` (the action is one of the ``horizon`` steps; None: ``F "unsafe"``).

    Parameters
    ----------
    mdp : FiniteMDP
    horizon : int >= 1 or None
    model : stormpy.models.SparseMdp, optional
        ``to_stormpy(mdp)``, if already built.
    precision : float
        Relative precision of the unbounded check.

    Returns
    -------
    ndarray of float64, shape (n_states,)
    """
    horizon = _check_horizon(horizon)
    return storm_values(mdp, horizon, model=model, precision=precision)[:mdp.n_states]


def expand(mdp: FiniteMDP, values: np.ndarray) -> np.ndarray:
    """One step for the action: ``q(s, a) = sum_c P(c | s, a) values[c]`` over the
    columns (states, FAIL, DONE), with :func:`~shieldkit.formal.analyse`'s conventions
    (1.0 for an action without outcomes and in the unsafe states, at most 1.0).

    Parameters
    ----------
    mdp : FiniteMDP
    values : ndarray of shape (n_states + 2,)
        Per column; FAIL's must be 1 and DONE's 0.

    Returns
    -------
    ndarray of float64, shape (n_states, n_actions)
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (mdp.n_states + 2,):
        raise InvalidInputError(f"values has shape {values.shape}, expected "
                                f"({mdp.n_states + 2},): the states, FAIL, DONE")
    matrix = mdp.transitions
    q = np.asarray(matrix @ values, dtype=np.float64).reshape(mdp.n_states, mdp.n_actions)
    q[(np.diff(matrix.indptr) == 0).reshape(q.shape)] = 1.0
    q[mdp.unsafe_states] = 1.0
    return np.minimum(q, 1.0, out=q)


def storm_reach_probability(mdp: FiniteMDP, horizon: int | None = None, *,
                            model: Any = None, precision: float = PRECISION) -> np.ndarray:
    """Storm's counterpart of ``analyse(mdp, horizon).action_risk`` (q_H): Storm's
    ``Pmin=? [F<=horizon-1 "unsafe"]`` (None: ``F "unsafe"``, sound at ``precision``)
    expanded by one step (:func:`expand`).

    Parameters
    ----------
    mdp : FiniteMDP
    horizon : int >= 1 or None
    model : stormpy.models.SparseMdp, optional
        ``to_stormpy(mdp)``, if already built.
    precision : float
        Relative precision of the unbounded check.

    Returns
    -------
    ndarray of float64, shape (n_states, n_actions)
    """
    horizon = _check_horizon(horizon)
    steps = None if horizon is None else horizon - 1
    return expand(mdp, storm_values(mdp, steps, model=model, precision=precision))


def _bits(bitvector: Any, size: int) -> np.ndarray:
    out = np.zeros(size, dtype=bool)
    out[np.fromiter(bitvector, dtype=np.int64)] = True
    return out


def storm_prob01(mdp: FiniteMDP, *, model: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Storm's graph-based prob0 and prob1 sets of ``Pmin=? [F "unsafe"]``
    (``stormpy.analysis.compute_prob01_states``).

    Parameters
    ----------
    mdp : FiniteMDP
    model : stormpy.models.SparseMdp, optional
        ``to_stormpy(mdp)``, if already built.

    Returns
    -------
    never, certain : ndarray of bool, shape (n_states,)
        Least probability of ever failing 0 (the winning region) and 1 (the counterpart
        of :func:`~shieldkit.formal.certain_failure`).
    """
    stormpy = _stormpy()
    model = to_stormpy(mdp) if model is None else model
    prop = stormpy.parse_properties(_formula(None))[0]
    prob0, prob1 = stormpy.analysis.compute_prob01_states(model, prop)
    size = model.nr_states
    n = mdp.n_states
    return _bits(prob0, size)[:n], _bits(prob1, size)[:n]


def storm_winning_region(mdp: FiniteMDP, *, model: Any = None) -> np.ndarray:
    """Storm's counterpart of :func:`~shieldkit.formal.winning_region`: the prob0 set of
    ``Pmin=? [F "unsafe"]``, shape (n_states,), bool."""
    return storm_prob01(mdp, model=model)[0]
