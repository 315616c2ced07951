"""The reproductions' configurations (paper Tables II and III) and the paper's figures."""

from __future__ import annotations

from dataclasses import dataclass, field

from shieldkit.agents.tabular import AgentConfig

#: The paper's published figures (section IV), for the table beside ours.
PAPER = {
    "cliff": {"reward_none_start": -1432.0, "reward_ca_start": -422.0,
              "reward_change_start": 0.7053, "reward_change_end": 0.3708,
              "unsafe_none": 13.9, "unsafe_change": -0.7697},
    "cartpole": {"reward_none": 19.2, "reward_ca": 26.0, "reward_change": 0.3541,
                 "unsafe_none": 9.1, "unsafe_ca": 5.1, "unsafe_change": -0.4395},
}



@dataclass(frozen=True)
class CliffConfig:
    """The Cliff Walking reproduction (paper section III.B, Tables II and III)."""

    #: Agents (seeds) per shield.
    seeds: int = 10
    #: Training episodes per agent.
    episodes: int = 250
    #: Steps after which an episode is truncated.
    max_steps: int = 100
    #: Root seed; every other seed is derived from it.
    root_seed: int = 0
    #: Off-grid moves: "blocked" (unavailable; matches the paper's -1432 start) or "stay".
    walls: str = "blocked"
    #: Full and controlled grid sizes (width, height).
    full: tuple[int, int] = (12, 4)
    controlled: tuple[int, int] = (6, 4)
    #: Episodes recorded in the controlled grid with epsilon = collect_epsilon.
    collect_episodes: int = 100
    collect_epsilon: float = 0.9
    #: State encoding of the default CA-MLP and the lookup table (see GridFeatures).
    encoding: str = "local"
    #: Further CA-MLP encodings trained and compared (named ca-mlp-<encoding>).
    other_encodings: tuple[str, ...] = ("absolute", "normalised")
    #: MLP hidden units (paper: 190), epochs of full-batch Adam at learning rate 0.01
    #: (500 already separate the controlled data exactly; measured: same recall and
    #: precision on the full grid at 300, 500 and 1000).
    hidden: int = 190
    epochs: int = 500
    #: Shield threshold (paper: 70 %) and fallback (paper: best-valued permitted action).
    threshold: float = 0.7
    fallback: str = "best"
    #: Tabular agent (paper Table II).
    agent: AgentConfig = field(default_factory=AgentConfig)
    #: Smoothing window of the figures (paper: 10 for Cliff Walking).
    smoothing: int = 10


@dataclass(frozen=True)
class CartPoleConfig:
    """The Cart Pole reproduction, plus horizon shields that make the shield matter."""

    seeds: int = 10
    episodes: int = 500
    max_steps: int = 100
    root_seed: int = 0
    #: Episodes recorded in the controlled setup (pole within +-40 degrees).
    collect_episodes: int = 100
    collect_epsilon: float = 0.9
    #: Horizon H of the horizon labels ("unsafe within H steps") and of the look-ahead
    #: oracle ``oracle-h`` (``CartPoleHorizonModel(horizon=H)``), both counting the action
    #: as step 1 (the Labels section of :mod:`shieldkit.evaluation.dataset`). In
    #: 0.1.0 the oracle looked one step further (H + 1 states) than the labels.
    horizon: int = 10
    #: Gain of the look-ahead oracle's backup controller (push right iff
    #: theta + gain * theta_dot > 0).
    backup_gain: float = 0.5
    #: Reward: "survival" (+1 per safe step, 0 when unsafe), "constant" (+1) or "penalty".
    reward: str = "survival"
    #: End the episode on entering the unsafe set (default: no, count every unsafe step).
    terminate_when_unsafe: bool = False
    #: MLP hidden units (paper: 890); inputs are theta and theta_dot (paper). Adam at
    #: lr 0.01 on minibatches: measured on ~9,600 transitions, 20 epochs of 512 fit in
    #: 0.9 s with the loss and accuracy of 300 full-batch epochs (33 s).
    hidden: int = 890
    epochs: int = 20
    batch_size: int = 512
    threshold: float = 0.7
    fallback: str = "best"
    agent: AgentConfig = field(default_factory=AgentConfig)
    #: Smoothing window of the figures (paper: 30 for Cart Pole).
    smoothing: int = 30


#: The maps of the FrozenLake reproduction: (name, rows). "8x8" and "4x4" are Gymnasium's
#: own ``MAPS``; "5x5" is ``generate_random_map(5, p=0.8, seed=109)``, kept because its
#: start is outside the winning region (least probability of ever falling: 0.2) while
#: the goal can be reached safely once inside it.
FROZEN_LAKE_MAPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("8x8", ("SFFFFFFF", "FFFFFFFF", "FFFHFFFF", "FFFFFHFF", "FFFHFFFF", "FHHFFFHF",
             "FHFFHFHF", "FFFHFFFG")),
    ("4x4", ("SFFF", "FHFH", "FFFH", "HFFG")),
    ("5x5", ("SHFFF", "FFFFH", "HFFFF", "FHFFF", "FFFFG")),
)


@dataclass(frozen=True)
class FrozenLakeConfig:
    """The FrozenLake reproduction: formal shields from the known MDP, a shield from an
    interval model learned in a controlled setup, and a CA-MLP, on several maps."""

    seeds: int = 10
    #: Training episodes per agent (epsilon reaches 0.08 at episode 500).
    episodes: int = 500
    #: FrozenLake-v1's ``max_episode_steps``, and the cut of collected episodes.
    max_steps: int = 100
    root_seed: int = 0
    #: (name, rows) of each map; the first is the main one.
    maps: tuple[tuple[str, tuple[str, ...]], ...] = FROZEN_LAKE_MAPS
    slippery: bool = True
    #: Per-step delta-shields: permit an action iff its least probability of falling
    #: within ``delta_horizon`` steps (None: ever) is <= delta.
    deltas: tuple[float, ...] = (0.01, 0.05, 0.2, 0.5)
    delta_horizon: int | None = None
    #: Episode-wide risk-budget shields: P(the episode falls) <= max(budget, v(start)).
    budgets: tuple[float, ...] = (0.05, 0.2, 0.5)
    #: Episodes recorded in the controlled setup (a hole returns the agent to the start)
    #: with epsilon = collect_epsilon; each cut at max_steps (measured on 8x8: 1,000
    #: episodes leave 70 of 212 decision pairs below min_visits and the CA-MLP at recall
    #: 0.88; 3,000 leave 46, recall 0.99, in 2.5 s).
    collect_episodes: int = 3000
    collect_epsilon: float = 0.9
    #: The learned interval model: confidence 1 - alpha; support "observed": a pair's
    #: observed support is trusted where, with every nonzero transition probability
    #: >= 1/3 (FrozenLake's slips; 1 without slips), missing an outcome is unlikely,
    #: that chance charged to alpha (learned_p_min); "all": no assumption (sound,
    #: wider). Pairs seen fewer than min_visits times are dropped (risk 1); the bounds
    #: need no such filter.
    alpha: float = 0.05
    support: str = "observed"
    min_visits: int = 0
    #: Horizon and per-step deltas of the learned delta-shields, and the budgets of the
    #: learned risk-budget shields (on the unbounded learned bound, which robust
    #: iteration down from 1 leaves near 1 where the data seldom reach the goal).
    learned_horizon: int = 10
    learned_deltas: tuple[float, ...] = (0.05, 0.2)
    learned_budgets: tuple[float, ...] = (0.2,)
    #: CA-MLP on the 4-neighbour features (paper: 190 hidden units, lr 0.01, Adam).
    hidden: int = 190
    epochs: int = 500
    #: Threshold of the one-step oracle and the CA-MLP (paper: 70 %), and the fallback.
    threshold: float = 0.7
    fallback: str = "best"
    agent: AgentConfig = field(default_factory=AgentConfig)
    #: Smoothing window of the learning curves (a 0/1 reward needs a wide one).
    smoothing: int = 30


@dataclass(frozen=True)
class SpecCase:
    """One specification of the ``specs`` reproduction: an environment, the regions its
    formula names, and the formula (past-time LTL, :func:`shieldkit.specs.compile_formula`).

    The specification an agent must keep is the formula *and* the environment's own
    unsafe set (FrozenLake's holes, Cliff Walking's cliff): the product's FAIL."""

    #: Short name: the prefix of the case's rows in results.json ("<name>/<shield>").
    name: str
    #: "frozenlake" (the map ``rows``) or "cliff" (Gymnasium's ``CliffWalking-v1``).
    env: str
    formula: str
    #: Named regions the formula reads: (proposition, ((row, col), ...)); the tiles
    #: ("start", "frozen", "hole", "goal"; the cliff's "start", "goal", "edge") are
    #: labelled too.
    regions: tuple[tuple[str, tuple[tuple[int, int], ...]], ...] = ()
    rows: tuple[str, ...] = ()
    slippery: bool = True
    #: End the episode at a violation (as a hole ends it): for a formula whose violation
    #: does not end the episode by itself, so that the tabular agent never goes on
    #: outside the product (where its observation would freeze).
    terminate_on_violation: bool = False
    #: The property in words, for the report.
    text: str = ""


#: FrozenLake's 8x8 map (Gymnasium's ``MAPS["8x8"]``).
LAKE_8X8 = FROZEN_LAKE_MAPS[0][1]

#: The specifications of the ``specs`` reproduction: two on the slippery 8x8 lake, one on
#: the deterministic cliff (on the slippery one SARSA seldom reaches the goal within the
#: episode budget, and every product state is winning, so the rows cannot differ either).
SPEC_CASES: tuple[SpecCase, ...] = (
    SpecCase("lake-checkpoint", "frozenlake", "G (goal -> O checkpoint)",
             (("checkpoint", ((2, 0),)),), LAKE_8X8,
             text="the goal only after the checkpoint cell (2, 0), and never a hole"),
    SpecCase("lake-thin-ice", "frozenlake", "G !(thin & Y thin & Y Y thin & Y Y Y thin)",
             (("thin", tuple((0, c) for c in range(3, 7))),), LAKE_8X8,
             terminate_on_violation=True,
             text="at most 3 steps in a row on the thin ice of the top row, columns 3 to 6 "
                  "(the fourth breaks it and ends the episode), and never a hole"),
    SpecCase("cliff-top-row", "cliff", "G (goal -> O top)",
             (("top", tuple((0, c) for c in range(12))),), slippery=False,
             text="the goal only after a visit to the top row, and never the cliff"),
)


@dataclass(frozen=True)
class SpecsConfig:
    """The ``specs`` reproduction: temporal specifications, shields on the product of
    the MDP with the specification's automaton against the plain unsafe-set shield."""

    seeds: int = 10
    episodes: int = 500
    #: Steps after which an episode is truncated.
    max_steps: int = 100
    root_seed: int = 0
    cases: tuple[SpecCase, ...] = SPEC_CASES
    #: The product delta-shield: an action is permitted iff its least probability of a
    #: violation within ``delta_horizon`` steps (the action is step 1) is <= delta.
    delta: float = 0.05
    delta_horizon: int | None = 10
    #: The product risk budget: P(the episode violates) <= max(budget, v(start)).
    budget: float = 0.1
    fallback: str = "best"
    agent: AgentConfig = field(default_factory=AgentConfig)
    #: Smoothing window of the learning curves.
    smoothing: int = 20
