"""Cliff Walking and its exact shield, shared by the learner tests (tests/learners,
tests/evaluation)."""

from __future__ import annotations

from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures


def cliff_env() -> CliffWalkingEnv:
    """The full 12x4 Cliff Walking grid (a factory: ``compare`` takes it as ``env``)."""
    return CliffWalkingEnv(12, 4)


def cliff_shield(seed: int | None = None, fallback: str = "best") -> Shield:
    """The exact (oracle) shield of the 12x4 grid, precomputed."""
    return Shield(OraclePredictor(CliffWalkingModel(12, 4)), fallback=fallback,
                  features=GridFeatures(12, 4, "index"))
