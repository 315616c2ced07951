"""The product state as the observation: a toy-text environment seen over (s, q).

:class:`ProductObservation` wraps an environment whose observation is the state of the
MDP a :class:`~shieldkit.specs.ProductMDP` was built from (a Gymnasium toy-text
environment, for instance) and replaces it by the product index of (MDP state,
automaton state). It tracks the automaton through ``product.monitor`` by the package's
convention (:mod:`shieldkit.specs.labels`): at reset the automaton reads the first
observation's label, after every step the label of the state entered. So:

- every formal shield built on the product (``delta_shield(product, ...)``,
  ``winning_region_shield(product)``, ``RiskBudgetShield(product, delta)``) gates the
  wrapped environment through the ordinary :class:`~shieldkit.wrappers.ShieldWrapper`
  or the episode loop, its observation being its state;
- a tabular agent learns over (s, q): the observation space is
  ``Discrete(product.n_states)``;
- a shield of the MDP alone decides on the same observations through
  :class:`BaseStateFeatures` (the MDP state of a product index).

Each step's ``info`` gets ``"automaton_state"`` (q after the step), ``"violation"``
(bool: q is a bad state, the specification is violated), ``"product_state"`` and
``"in_product"``. With ``violation_is_unsafe=True`` the step on which the specification
becomes violated also sets ``info["unsafe"]`` and adds 1 to ``info["cost"]``
(Safety-Gymnasium's convention), so the episode loop and ``compare`` count violations as
unsafe steps; a violation is final (bad states are absorbing), so an episode counts it
once (a first observation that violates is reported in the reset's ``info`` and costs
nothing: no step was taken).

**Outside the product.** The product holds only the reachable pairs, and a terminal MDP
state (entered, the episode ends) or the successor of a violating pair is none of them.
When a step enters a pair that is not in the product, the observation stays the last
valid index and ``info["in_product"]`` is False until the next reset (the automaton
state in ``info`` is still tracked). An episode that goes on after a violation thus
shows a tabular learner one frozen observation: pass ``terminate_on_violation=True`` to
end the episode at a violation (as FrozenLake's holes end it) when that matters.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.features import FeatureMap
from shieldkit.info import COST, GOAL, UNSAFE
from shieldkit.specs.product import ProductMDP

#: Keys of ``info`` that :class:`ProductObservation` writes.
AUTOMATON_STATE = "automaton_state"
VIOLATION = "violation"
PRODUCT_STATE = "product_state"
IN_PRODUCT = "in_product"

__all__ = ["AUTOMATON_STATE", "IN_PRODUCT", "PRODUCT_STATE", "VIOLATION",
           "BaseStateFeatures", "ProductObservation"]


def _state(observation: Any, n_states: int) -> int:
    """An MDP state index from a toy-text observation (an int or a 0-d array)."""
    if isinstance(observation, np.ndarray) and observation.shape == ():
        observation = observation.item()
    if (isinstance(observation, bool | np.bool_)
            or not isinstance(observation, int | np.integer)
            or not 0 <= observation < n_states):
        raise InvalidInputError(f"observation == {observation!r}, expected an MDP state "
                                f"index in [0, {n_states}) (a toy-text environment's "
                                f"observation)")
    return int(observation)


class ProductObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Observations become product indices; ``info`` reports the automaton.

    Parameters
    ----------
    env : gymnasium.Env
        Observations are the MDP states of ``product.base`` (ints).
    product : ProductMDP
        The MDP and the specification (:func:`~shieldkit.specs.product`).
    violation_is_unsafe : bool, default False
        Mark the step that violates the specification unsafe (``info["unsafe"] =
        True``, ``info["cost"] += 1``).
    terminate_on_violation : bool, default False
        End the episode (``terminated=True``, ``info["goal"] = False`` unless the
        environment ended it itself) at the step that violates the specification.

    Attributes
    ----------
    product : ProductMDP
    automaton_state : int or None
        The automaton state after the last reset or step (None before the first reset).
    product_state : int or None
        The current observation (the last valid product index).
    in_product : bool
        Whether the episode's pair is still a state of the product.

    Examples
    --------
    >>> import gymnasium as gym
    >>> from shieldkit.specs import frozen_lake_labels, precedence, product, toy_text_mdp
    >>> env = gym.make("FrozenLake-v1", is_slippery=False)
    >>> mdp, terminal = toy_text_mdp(env)
    >>> spec = product(mdp, precedence("goal", "checkpoint"),
    ...                frozen_lake_labels(env, {"checkpoint": [1]}), terminal_states=terminal)
    >>> env = ProductObservation(env, spec)
    >>> obs, info = env.reset(seed=0)
    >>> spec.pair(obs), info["automaton_state"]
    ((0, 0), 0)
    >>> obs, *_, info = env.step(2)  # right, into the checkpoint (cell 1)
    >>> spec.pair(obs), info["violation"]
    ((1, 1), False)
    """

    def __init__(self, env: gym.Env, product: ProductMDP, *, violation_is_unsafe: bool = False,
                 terminate_on_violation: bool = False) -> None:
        if not isinstance(env, gym.Env):
            raise InvalidInputError(f"env == {env!r}, expected a gymnasium.Env")
        if not isinstance(product, ProductMDP):
            raise InvalidInputError(f"product == {product!r}, expected a ProductMDP "
                                    f"(shieldkit.specs.product(mdp, automaton, labeller))")
        for name, flag in (("violation_is_unsafe", violation_is_unsafe),
                           ("terminate_on_violation", terminate_on_violation)):
            if not isinstance(flag, bool):
                raise InvalidInputError(f"{name} == {flag!r}, expected True or False")
        space = env.observation_space
        if not isinstance(space, gym.spaces.Discrete) or int(space.n) != product.base.n_states:
            raise InvalidInputError(
                f"env's observation space is {space}, expected Discrete("
                f"{product.base.n_states}): the states of the product's MDP")
        gym.utils.RecordConstructorArgs.__init__(
            self, product=product, violation_is_unsafe=violation_is_unsafe,
            terminate_on_violation=terminate_on_violation)
        gym.Wrapper.__init__(self, env)
        self.product = product
        self.violation_is_unsafe = violation_is_unsafe
        self.terminate_on_violation = terminate_on_violation
        self.observation_space = gym.spaces.Discrete(product.n_states)
        self._monitor = product.monitor
        self._bad = product.automaton.bad.tolist()
        self._n_base = product.base.n_states
        # (s, q) -> product index or -1: one array lookup per new pair, a dict after
        self._known: dict[tuple[int, int], int] = {}
        self.automaton_state: int | None = None
        self.product_state: int | None = None
        self.in_product = False
        self._mdp_state = 0

    def _index(self, s: int, q: int) -> int:
        index = self._known.get((s, q))
        if index is None:
            index = int(self.product.states_of(np.array([s]), np.array([q]))[0])
            self._known[(s, q)] = index
        return index

    def _report(self, info: dict[str, Any]) -> bool:
        violation = bool(self._bad[self.automaton_state])
        info[AUTOMATON_STATE] = self.automaton_state
        info[VIOLATION] = violation
        info[PRODUCT_STATE] = self.product_state
        info[IN_PRODUCT] = self.in_product
        return violation

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[int, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        s = _state(obs, self._n_base)
        q = self._monitor.start(s, info)
        index = self._index(s, q)
        if index < 0:
            raise InvalidInputError(
                f"the episode starts in MDP state {s} with automaton state {q}, which is "
                f"not a state of the product: build it with initial_states covering {s} "
                f"(its start states are {self.product.start_states.tolist()})")
        self._mdp_state, self.automaton_state = s, q
        self.product_state, self.in_product = index, True
        self._report(info)
        return index, info

    def step(self, action: Any) -> tuple[int, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.automaton_state is None:
            raise InvalidInputError("step() before reset(): the automaton starts at reset")
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        s2 = _state(next_obs, self._n_base)
        was_violated = self._bad[self.automaton_state]
        q2 = self._monitor.step(self.automaton_state, self._mdp_state, action, s2, info)
        self._mdp_state, self.automaton_state = s2, q2
        if self.in_product:
            index = self._index(s2, q2)
            if index >= 0:
                self.product_state = index
            else:
                self.in_product = False
        violation = self._report(info)
        if violation and not was_violated:
            if self.violation_is_unsafe:
                info[UNSAFE] = True
                info[COST] = float(info.get(COST, 0.0)) + 1.0
            if self.terminate_on_violation and not terminated:
                terminated = True
                info[GOAL] = False
        assert self.product_state is not None  # set by reset
        return self.product_state, reward, terminated, truncated, info


class BaseStateFeatures(FeatureMap):
    """The MDP state of a product index, as one feature: a shield of the MDP alone (a
    :class:`~shieldkit.formal.predictors.MDPRiskPredictor` or winning region of
    ``product.base``) decides on :class:`ProductObservation`'s observations with it.

    Parameters
    ----------
    mdp_states : array-like of int, shape (n_product_states,)
        The MDP state of each product index (``product.mdp_states``); :meth:`of` takes
        the product.

    Examples
    --------
    >>> from shieldkit.formal import FiniteMDP
    >>> from shieldkit.formal.predictors import WinningRegionPredictor
    >>> from shieldkit.shield import Shield
    >>> # plain = FiniteMDP.from_gymnasium(env, unsafe); spec = product(...)
    >>> # Shield(WinningRegionPredictor(plain).fit(), 0.5, "best",
    >>> #        BaseStateFeatures.of(spec))
    """

    n_features = 1

    def __init__(self, mdp_states: Any) -> None:
        states = np.asarray(mdp_states)
        if states.ndim != 1 or not len(states) or states.dtype.kind not in "iu" or (
                states.min() < 0):
            raise InvalidInputError(f"mdp_states == {mdp_states!r}, expected a non-empty "
                                    f"1-d array of MDP state indices >= 0")
        self._states = states.astype(np.float64)
        self._states.setflags(write=False)
        self.n_observations = len(states)

    @classmethod
    def of(cls, product: ProductMDP) -> BaseStateFeatures:
        """The features of ``product``'s indices."""
        if not isinstance(product, ProductMDP):
            raise InvalidInputError(f"product == {product!r}, expected a ProductMDP")
        return cls(product.mdp_states)

    def transform(self, observations: Any) -> np.ndarray:
        index = np.asarray(observations).reshape(-1)
        if len(index) and (index.dtype.kind not in "iuf" or not np.all(index == np.round(index))
                           or index.min() < 0 or index.max() >= self.n_observations):
            raise InvalidInputError(f"observations must be product indices in [0, "
                                    f"{self.n_observations}), got {index[:5].tolist()!r}")
        return self._states[index.astype(np.int64)].reshape(-1, 1)

    def to_config(self) -> dict[str, Any]:
        return {"mdp_states": self._states.astype(np.int64).tolist()}
