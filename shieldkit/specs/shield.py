"""A shield for a temporal specification at run time: the automaton state is its memory.

:class:`SpecificationShield` is a :class:`~shieldkit.shield.StatefulShield` over a
:class:`~shieldkit.specs.ProductMDP`: its memory in each sub-environment is the product
state (MDP state, automaton state) of the running episode, started by
:meth:`~SpecificationShield.start_episode` (the automaton reads the first observation's
label) and advanced by :meth:`~SpecificationShield.observe` (it reads the label of the
state entered). A decision in an observation is the decision of a product shield in the
current product state: an action is permitted iff its least probability of violating
the specification (or of reaching the MDP's unsafe set) within ``horizon`` steps is at
most ``delta``, :func:`~shieldkit.formal.analyse` on the product. Every wrapper, the
episode loop and the batch path drive it through the stateful-shield contract, so a
vector environment runs one automaton per sub-environment.

What it guarantees is exactly the product's: under the MDP model, per step (as a
:func:`~shieldkit.formal.delta_shield`); with ``delta=0`` and ``horizon=None``, no
violation is ever reached with positive probability from a state where that is possible.
Once the specification is violated the product state is a violating one, from which
every action fails: every action has risk 1, nothing is permitted, and each decision is
flagged ``no_safe_action`` (the ``when_none_permitted`` rule chooses, by default the
proposal). So it is when the episode leaves the product (a terminal MDP state was
entered, or the model says the observation cannot follow), until the next
``start_episode``.

With state labels (:class:`~shieldkit.specs.StateLabels`), the label of the state entered
is all the automaton reads, so the next product state of every (product state, MDP state
entered) is computed once, a table of at most :data:`MAX_SUCCESSOR_TABLE` entries;
:meth:`~SpecificationShield.observe` is then one lookup.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError
from shieldkit.fallback import LEAST_RISKY, Fallback, NonePermittedSpec
from shieldkit.formal.analysis import TOLERANCE
from shieldkit.formal.predictors import MDPRiskPredictor
from shieldkit.shield import StatefulShield
from shieldkit.shield.rows import Row, readonly
from shieldkit.shield.scorer import check_mask
from shieldkit.specs.labels import StateLabels
from shieldkit.specs.product import ProductMDP

#: Largest (product states x MDP states) successor table built (int64: 8 bytes each).
MAX_SUCCESSOR_TABLE = 4_000_000


class SpecificationShield(StatefulShield):
    """Gates actions by their risk of violating a specification, tracking its automaton.

    Parameters
    ----------
    product : ProductMDP
        The MDP and the specification (:func:`~shieldkit.specs.product`).
    delta : float in [0, 1], default 0.0
        An action is permitted iff its least probability of a violation within
        ``horizon`` steps is ``<= delta`` (the action counts as step 1).
    horizon : int or None, default None
        None: unbounded (the episode's remaining steps).
    fallback : str or Fallback, default "best"
    when_none_permitted : "least-risky", int or callable, default "least-risky"
        As for :class:`~shieldkit.Shield`.
    tol : float
        Value iteration's tolerance when unbounded.

    Examples
    --------
    FrozenLake 4x4 without slipping: never step on cell 2 once cell 1 was visited.

    >>> import gymnasium as gym
    >>> from shieldkit.specs import absence_after, frozen_lake_labels, product, toy_text_mdp
    >>> from shieldkit.specs.shield import SpecificationShield
    >>> env = gym.make("FrozenLake-v1", is_slippery=False)
    >>> mdp, terminal = toy_text_mdp(env)
    >>> labels = frozen_lake_labels(env, {"one": [1], "two": [2]})
    >>> spec = product(mdp, absence_after("one", "two"), labels, terminal_states=terminal)
    >>> shield = SpecificationShield(spec)
    >>> shield.start_episode(0)
    >>> shield.action_mask(0)  # every move is fine before cell 1
    array([ True,  True,  True,  True])
    >>> shield.observe(0, 2, 1)  # right, into cell 1
    >>> shield.action_mask(1)  # right (2) would now enter cell 2
    array([ True,  True, False,  True])
    """

    def __init__(self, product: ProductMDP, delta: float = 0.0, horizon: int | None = None,
                 *, fallback: str | Fallback = "best", tol: float = TOLERANCE,
                 when_none_permitted: NonePermittedSpec = LEAST_RISKY) -> None:
        if not isinstance(product, ProductMDP):
            raise InvalidInputError(f"product == {product!r}, must be a ProductMDP "
                                    f"(shieldkit.specs.product(mdp, automaton, labeller))")
        super().__init__(MDPRiskPredictor(product, horizon, tol).fit(),
                         threshold=check_probability(delta, "delta"), fallback=fallback,
                         when_none_permitted=when_none_permitted)
        self.product = product
        self._successors = _successor_table(product)
        self._n_base = product.base.n_states
        # Per product state, as Python ints: read at every step.
        self._mdp_state_of = product.mdp_states.tolist()
        self._automaton_state_of = product.automaton_states.tolist()

    @property
    def delta(self) -> float:
        """The permitted probability of a violation per decision."""
        return self.threshold

    # ------------------------------------------------------------------ the memory
    def initial_memory(self, observation: Any) -> int:
        """The product state at the start: the automaton has read the first label."""
        return self.product.start(observation)

    def next_memory(self, memory: int | None, observation: Any, action: int,
                    next_observation: Any, info: Any) -> int | None:
        """The product state after the step (None once the episode left the product:
        a terminal MDP state, or a pair the model does not reach)."""
        if memory is None:
            return None
        successors = self._successors
        if (successors is not None and (next_observation.__class__ is int
                                        or isinstance(next_observation, np.integer))
                and 0 <= next_observation < self._n_base):
            index = successors.item(memory, next_observation)
            return None if index < 0 else index
        q = self.product.monitor.step(self._automaton_state_of[memory], observation, action,
                                      next_observation, info)
        if not self.product.has_state(int(next_observation), q):
            return None
        return self.product.state_of(int(next_observation), q)

    def _row(self, observation: Any, action_mask: Any, scores: Any, env: int) -> Row:
        if self.memory(env) is not None:
            return super()._row(observation, action_mask, scores, env)
        k = self.n_actions
        available = None if action_mask is None else check_mask(action_mask, k)
        return self._scorer.row_of(readonly(np.ones(k)), readonly(np.zeros(k, dtype=bool)),
                                   available)

    def scoring_state(self, memory: int, observation: Any) -> int:
        """The product state the risks are read in."""
        if self._mdp_state_of[memory] != observation:
            raise InvalidInputError(
                f"observation == {observation!r}, but the episode's product state is in "
                f"MDP state {self._mdp_state_of[memory]}: observe every executed step")
        return memory

    def memory_info(self, *, env: int = 0) -> dict[str, Any]:
        """``{"automaton_state": q, "product_state": index}`` of sub-environment ``env``
        (None for both once its episode left the product, or before it started)."""
        memory = self._memories.get(env)
        if memory is None:
            return {"automaton_state": None, "product_state": None}
        return {"automaton_state": self._automaton_state_of[memory], "product_state": memory}

    def automaton_state(self, env: int = 0) -> int | None:
        """Sub-environment ``env``'s automaton state (None once its episode left the
        product)."""
        memory = self.memory(env)
        return None if memory is None else self._automaton_state_of[memory]


def _successor_table(product: ProductMDP) -> np.ndarray | None:
    """The product state after entering each MDP state from each product state, shape
    (n_product, n_mdp), int64, -1 where the pair is not in the product; None when the
    labeller reads more than the state entered, or the table would be too large."""
    n_product, n_base = product.n_states, product.base.n_states
    if not isinstance(product.labeller, StateLabels) or n_product * n_base > MAX_SUCCESSOR_TABLE:
        return None
    letters = product.monitor.letters(product.labeller.state_letters(n_base))
    next_q = product.automaton.table[product.automaton_states[:, None], letters[None, :]]
    entered = np.broadcast_to(np.arange(n_base), next_q.shape)
    table = product.states_of(entered.ravel(), next_q.ravel()).reshape(next_q.shape)
    table.setflags(write=False)
    return table
