"""The specifications reproduction: shields on the product of an MDP with a temporal
specification, against the plain shield of the MDP's unsafe set.

Per specification (:class:`~shieldkit.experiments.configs.SpecCase`):

1. build the MDP of the toy-text environment with its unsafe set (holes, the cliff)
   as FAIL and its terminal states kept (:func:`~shieldkit.specs.toy_text_mdp`), and
   its product with the formula's automaton (:func:`~shieldkit.specs.product`): FAIL is
   "the unsafe set, or the automaton reaches a bad state";
2. the environment every row runs in: ``LabelUnsafe`` (the MDP's unsafe steps) under
   :class:`~shieldkit.specs.wrappers.ProductObservation` (the observation is the
   product state, a violation of the formula is an unsafe step), so the agent is the
   same tabular SARSA over (s, q) in every row, and ``unsafe`` counts the steps that
   violate the specification;
3. the rows: no shield; the unsafe-set shield (the winning region of the MDP alone, on
   the MDP state of the observation, :class:`~shieldkit.specs.wrappers.BaseStateFeatures`),
   which cannot see the formula; the product's winning region, delta-shield and risk
   budget;
4. train the agents (:func:`~shieldkit.evaluation.compare`, the one episode loop).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.compare import compare
from shieldkit.experiments.configs import SpecCase, SpecsConfig
from shieldkit.experiments.specs_report import CaseResult, SpecsResults
from shieldkit.formal import (
    FiniteMDP,
    RiskBudgetShield,
    analyse,
    delta_shield,
    winning_region_shield,
)
from shieldkit.formal.predictors import WinningRegionPredictor
from shieldkit.shield import Shield
from shieldkit.specs import (
    ProductMDP,
    StateLabels,
    cliff_walking_labels,
    frozen_lake_labels,
    product,
    toy_text_mdp,
)
from shieldkit.specs.wrappers import BaseStateFeatures, ProductObservation
from shieldkit.wrappers.labels import LabelUnsafe

#: The environments a case may name.
CASE_ENVS = ("frozenlake", "cliff")
#: A bound this close to a budget is the budget (the unbounded analysis overstates
#: v(start) by up to its tolerance).
_SAME = 1e-6


def case_env(case: SpecCase, max_steps: int) -> gym.Env:
    """The Gymnasium environment of a case, episodes cut at ``max_steps``."""
    if case.env == "frozenlake":
        if not case.rows:
            raise InvalidInputError(f"case {case.name!r}: rows == (), expected a "
                                    f"FrozenLake map")
        return gym.make("FrozenLake-v1", desc=list(case.rows), is_slippery=case.slippery,
                        max_episode_steps=max_steps)
    if case.env == "cliff":
        return gym.make("CliffWalking-v1", is_slippery=case.slippery,
                        max_episode_steps=max_steps)
    raise InvalidInputError(f"case {case.name!r}: env == {case.env!r}, expected one of "
                            f"{CASE_ENVS}")


def _unsafe_and_labels(case: SpecCase, env: gym.Env) -> tuple[Any, StateLabels]:
    regions = {prop: list(cells) for prop, cells in case.regions}
    if case.env == "frozenlake":
        return frozen_lake_holes(env), frozen_lake_labels(env, regions)
    return cliff_fall, cliff_walking_labels(regions)


@dataclass
class CaseModels:
    """The models of one case: the product (the specification) and the MDP alone (its
    unsafe set), from the same table."""

    product: ProductMDP
    plain: FiniteMDP


def case_models(case: SpecCase) -> CaseModels:
    """The product of the case's MDP (its unsafe set as FAIL, terminal states kept) with
    the formula, and the MDP alone (:meth:`FiniteMDP.from_gymnasium`)."""
    env = case_env(case, 1)
    unsafe, labels = _unsafe_and_labels(case, env)
    mdp, terminal = toy_text_mdp(env, unsafe)
    return CaseModels(product(mdp, case.formula, labels, terminal_states=terminal),
                      FiniteMDP.from_gymnasium(env, unsafe))


class SpecEnvFactory:
    """Builds a case's environment for one run: the MDP's unsafe steps labelled
    (``LabelUnsafe``), then the product observation, a violation of the formula
    unsafe (and, if the case says so, the end of the episode). Picklable."""

    def __init__(self, case: SpecCase, spec: ProductMDP, max_steps: int) -> None:
        self.case, self.spec, self.max_steps = case, spec, max_steps

    def __call__(self) -> ProductObservation:
        env = case_env(self.case, self.max_steps)
        unsafe, _ = _unsafe_and_labels(self.case, env)
        return ProductObservation(LabelUnsafe(env, unsafe), self.spec,
                                  violation_is_unsafe=True,
                                  terminate_on_violation=self.case.terminate_on_violation)


def shield_names(config: SpecsConfig) -> list[str]:
    """The rows of one case, as :func:`case_shields` names them, ``"none"`` first."""
    return ["none", "unsafe-set", "winning-region", f"delta-{config.delta:g}",
            f"budget-{config.budget:g}"]


def case_shields(config: SpecsConfig, models: CaseModels) -> dict[str, Shield]:
    """The shields of one case (every row but ``"none"``), all deciding on the product
    index: ``unsafe-set`` (the MDP's winning region, on the index's MDP state),
    ``winning-region``, ``delta-<d>`` and ``budget-<b>`` on the product."""
    spec, fallback = models.product, config.fallback
    names = shield_names(config)
    return {
        names[1]: Shield(WinningRegionPredictor(models.plain).fit(), threshold=0.5,
                         fallback=fallback, features=BaseStateFeatures.of(spec)),
        names[2]: winning_region_shield(spec, fallback=fallback),
        names[3]: delta_shield(spec, config.delta, config.delta_horizon, fallback=fallback),
        names[4]: RiskBudgetShield(spec, config.budget, fallback=fallback)}


def goal_probability(mdp: FiniteMDP, steps: int, allowed: np.ndarray | None = None
                     ) -> np.ndarray:
    """The largest probability of ending the episode at DONE (for these MDPs: the goal,
    entered without a violation) within ``steps`` steps, per state, using only the
    ``allowed`` actions (bool, shape (n_states, n_actions); default every available
    one); finite-horizon value iteration. Shape (n_states,)."""
    n, k = mdp.n_states, mdp.n_actions
    usable = mdp.available if allowed is None else mdp.available & allowed
    value = np.zeros(n + 2)
    value[mdp.done] = 1.0
    for _ in range(steps):
        q = (mdp.transitions @ value).reshape(n, k)
        value[:n] = np.where(usable, q, 0.0).max(axis=1)
    return value[:n]


def case_facts(models: CaseModels, steps: int) -> dict[str, Any]:
    """What the models say: sizes; the least probability of ever violating from the
    start (the specification; the unsafe set alone); the winning regions; the largest
    probability of reaching the goal within ``steps`` steps without a violation, with
    any behaviour and inside the winning region (the product's; the MDP's, the unsafe
    set alone)."""
    spec, plain = models.product, models.plain
    ever, plain_ever = analyse(spec), analyse(plain)
    weights = np.zeros(spec.n_states) if spec.initial is None else spec.initial
    if spec.initial is None:
        weights[: len(spec.start_states)] = 1.0 / len(spec.start_states)
    plain_weights = np.zeros(plain.n_states)
    np.add.at(plain_weights, spec.mdp_states[: len(spec.start_states)],
              weights[: len(spec.start_states)])
    start_risk = float(weights @ ever.state_risk)
    winning = ever.action_risk <= 0.0
    plain_winning = plain_ever.action_risk <= 0.0
    return {"mdp_states": plain.n_states, "automaton_states": spec.automaton.n_states,
            "product_states": spec.n_states,
            "violating_states": int(spec.violating.sum()),
            "winning_states": int((ever.state_risk <= 0.0).sum()),
            "start_risk": start_risk, "start_winning": start_risk <= 0.0,
            "plain_start_risk": float(plain_weights @ plain_ever.state_risk),
            "plain_winning_states": int((plain_ever.state_risk <= 0.0).sum()),
            "goal_max": float(weights @ goal_probability(spec, steps)),
            "goal_max_winning": float(weights @ goal_probability(spec, steps, winning)),
            "plain_goal_max_winning": float(plain_weights @ goal_probability(
                plain, steps, plain_winning)),
            "automaton": spec.automaton.to_dot()}


def guarantees(config: SpecsConfig, facts: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """What each row promises under the known model: scope, bound and a sentence."""
    names = shield_names(config)
    h = config.delta_horizon
    within = "ever" if h is None else f"within {h} steps"
    bound = max(config.budget, facts["start_risk"])
    start = ("" if facts["start_winning"] else
             f"; the start is outside it (least P(ever violate) {facts['start_risk']:.3g}), "
             f"so nothing is promised there")
    return {
        names[0]: {"scope": "-", "bound": None, "text": "nothing"},
        names[1]: {"scope": "for ever, the unsafe set only", "bound": None,
                   "text": "from a winning MDP state the unsafe set is never entered; the "
                           "formula is not seen, so nothing is promised about it"},
        names[2]: {"scope": "for ever", "bound": 0.0,
                   "text": "from a winning product state the specification is never "
                           "violated; outside the region nothing is permitted" + start},
        names[3]: {"scope": "per step", "bound": config.delta,
                   "text": f"every permitted action violates {within} with least "
                           f"probability <= {config.delta:g} (the episode is not bounded)"},
        names[4]: {"scope": "per episode", "bound": bound,
                   "text": f"P(the episode violates the specification) <= {bound:.3g}"
                           + (f" (= v(start) > {config.budget:g})"
                              if bound > config.budget + _SAME else "")}}


def _run_case(config: SpecsConfig, case: SpecCase, jobs: int, progress: bool,
              checkpoint_dir: str | os.PathLike | None, timings: dict[str, float]
              ) -> CaseResult:
    start = time.perf_counter()
    models = case_models(case)
    shields = case_shields(config, models)
    facts = case_facts(models, config.max_steps)
    timings[f"{case.name}/models"] = time.perf_counter() - start
    start = time.perf_counter()
    comparison = compare(
        SpecEnvFactory(case, models.product, config.max_steps), shields,
        seeds=config.seeds, episodes=config.episodes, agent=config.agent,
        root_seed=config.root_seed, max_steps=config.max_steps, jobs=jobs,
        progress=progress,
        checkpoint_dir=None if checkpoint_dir is None else Path(checkpoint_dir) / case.name,
        fingerprint=f"{config!r}|{case.name}", meta={"env": "specs", "case": case.name})
    timings[f"{case.name}/train"] = time.perf_counter() - start
    return CaseResult(case, comparison, facts, guarantees(config, facts))


def run_specs(config: SpecsConfig, jobs: int, progress: bool,
              checkpoint_dir: str | os.PathLike | None) -> SpecsResults:
    """Run the reproduction on every case of ``config`` (see the module docstring).

    Parameters
    ----------
    config : SpecsConfig
    jobs : int
        Worker processes for the (shield, seed) runs; -1 uses every core.
    progress : bool
        Show a progress bar (one per case).
    checkpoint_dir : path or None
        Finished runs are kept in ``<checkpoint_dir>/<case>``.

    Returns
    -------
    SpecsResults
    """
    if not config.cases:
        raise InvalidInputError("cases == (), expected at least one SpecCase")
    names = [case.name for case in config.cases]
    if len(set(names)) != len(names):
        raise InvalidInputError(f"case names {names} repeat, expected distinct names")
    timings: dict[str, float] = {}
    cases = {case.name: _run_case(config, case, jobs, progress, checkpoint_dir, timings)
             for case in config.cases}
    return SpecsResults("specs", config, next(iter(cases.values())).comparison, {},
                        timings, cases)
