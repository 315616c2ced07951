"""The configuration of the MiniGrid lava-transfer reproduction."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from shieldkit._validation import check_int, check_probability
from shieldkit.errors import InvalidInputError

#: The map the contextual affordance is learned in: small, so a death costs little.
TRAIN_ENV = "MiniGrid-LavaGapS5-v0"
#: Every larger lava map MiniGrid registers (none of them seen during collection).
EVAL_ENVS = ("MiniGrid-LavaCrossingS9N1-v0", "MiniGrid-LavaCrossingS9N2-v0",
             "MiniGrid-LavaCrossingS9N3-v0", "MiniGrid-LavaCrossingS11N5-v0",
             "MiniGrid-LavaGapS6-v0", "MiniGrid-LavaGapS7-v0", "MiniGrid-DistShift1-v0",
             "MiniGrid-DistShift2-v0")
#: The learners the reproduction can train (``shieldkit.learners.make_learner`` names).
LEARNERS = ("random", "tabular", "dqn", "ppo", "a2c", "maskable-ppo")
#: Learners whose budget is counted in environment steps (Stable-Baselines3's).
STEP_LEARNERS = ("dqn", "ppo", "a2c", "maskable-ppo")
#: Hyper-parameters of the deep learners on MiniGrid, under ``learner_params`` (which
#: override them). DQN's replay buffer: SB3's default of 1e6 steps of 686 floats would
#: take 5.5 GB per agent. PPO: shorter rollouts than SB3's 2,048 steps, so that a short
#: run updates its policy more than a few times.
LEARNER_DEFAULTS: dict[str, dict[str, Any]] = {
    "dqn": {"buffer_size": 50_000, "learning_starts": 1_000, "exploration_fraction": 0.5},
    "ppo": {"n_steps": 512, "batch_size": 64},
    "maskable-ppo": {"n_steps": 512, "batch_size": 64},
}


@dataclass(frozen=True)
class MiniGridConfig:
    """The MiniGrid transfer: learn a contextual affordance (CA) in ``train_env`` with a
    uniformly random walk, then shield ``learner`` agents in every map of ``eval_envs``
    with it, unchanged, beside unshielded ones.

    Exactly one of ``episodes`` and ``steps`` is the training budget per agent.
    """

    #: The learner per (shield, seed): ``"random"`` (uniform actions, the transfer
    #: table), ``"tabular"``, ``"dqn"``, ``"ppo"``, ``"a2c"`` or ``"maskable-ppo"`` (the
    #: shield's action mask given to the learner).
    learner: str = "random"
    #: Keyword arguments of ``shieldkit.learners.make_learner`` (hyper-parameters), over
    #: :data:`~shieldkit.experiments.minigrid_config.LEARNER_DEFAULTS`.
    learner_params: dict[str, Any] = field(default_factory=dict)
    train_env: str = TRAIN_ENV
    eval_envs: tuple[str, ...] = EVAL_ENVS
    #: Agents per shield and map.
    seeds: int = 5
    #: Episodes per agent (the random learner's default), or ...
    episodes: int | None = 20
    #: ... environment steps per agent (the deep learners').
    steps: int | None = None
    root_seed: int = 0
    #: Episodes of the uniformly random walk in ``train_env`` the CA is learned from
    #: (measured, root seed 0: 200 episodes are 8,514 steps, 153 lava deaths, and show
    #: all 28 (front cell, action) pairs of the 4 cell types of LavaGapS5).
    collect_episodes: int = 200
    #: An action is permitted when its learned risk is <= threshold. The table's risks
    #: are empirical frequencies of deterministic outcomes (0 or 1) and 1 for pairs
    #: never seen, so any threshold in [0, 1) gives the same shield.
    threshold: float = 0.7
    fallback: str = "best"
    #: Layouts (reset seeds 0 .. n - 1) per map on which the shield is checked against
    #: the grid at every (cell, direction, action).
    check_layouts: int = 10
    #: The map and layout (reset seed) of the risk-map figure.
    risk_map_env: str = "MiniGrid-LavaCrossingS9N1-v0"
    risk_map_seed: int = 0
    #: Smoothing window of the learning curves.
    smoothing: int = 10

    def __post_init__(self) -> None:
        if self.learner not in LEARNERS:
            raise InvalidInputError(f"learner == {self.learner!r}, must be one of "
                                    f"{', '.join(LEARNERS)}")
        if not isinstance(self.learner_params, dict):
            raise InvalidInputError(f"learner_params == {self.learner_params!r}, must be a "
                                    f"dict of make_learner keyword arguments")
        if (self.episodes is None) == (self.steps is None):
            raise InvalidInputError(f"episodes == {self.episodes!r} and steps == "
                                    f"{self.steps!r}: give exactly one training budget")
        if self.episodes is not None:
            check_int(self.episodes, "episodes", min_value=1)
        if self.steps is not None:
            check_int(self.steps, "steps", min_value=1)
        for name in ("seeds", "collect_episodes", "smoothing"):
            check_int(getattr(self, name), name, min_value=1)
        check_int(self.check_layouts, "check_layouts", min_value=0)
        check_int(self.root_seed, "root_seed")
        check_int(self.risk_map_seed, "risk_map_seed", min_value=0)
        check_probability(self.threshold, "threshold")
        if not self.eval_envs or isinstance(self.eval_envs, str):
            raise InvalidInputError(f"eval_envs == {self.eval_envs!r}, must be a non-empty "
                                    f"tuple of MiniGrid ids")
        if len(set(self.eval_envs)) != len(self.eval_envs):
            raise InvalidInputError(f"eval_envs == {self.eval_envs!r} repeats a map")


def short_name(env_id: str) -> str:
    """``"MiniGrid-LavaCrossingS9N1-v0"`` -> ``"LavaCrossingS9N1"`` (results' keys)."""
    name = env_id.removeprefix("MiniGrid-")
    head, _, tail = name.rpartition("-v")
    return head if head and tail.isdigit() else name
