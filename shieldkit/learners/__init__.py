"""Learners for :func:`~shieldkit.evaluation.compare.compare`: one name per algorithm.

>>> from shieldkit.learners import make_learner
>>> make_learner("random")
RandomLearner()

``make_learner(name, **params)`` builds a
:class:`~shieldkit.evaluation.learner.Learner`: ``"random"``, ``"tabular"`` (SARSA or
Q-learning, the paper's learner) or a Stable-Baselines3 algorithm (``"dqn"``, ``"ppo"``,
``"a2c"``, ``"maskable-ppo"``; ``pip install 'shieldkit[sb3]'``), trained through
:class:`~shieldkit.wrappers.ShieldWrapper` with the learner's own preferences.

Training an SB3 model of your own on a ``ShieldWrapper`` environment:
``shieldkit.learners.callbacks.ShieldCallback`` (a ``BaseCallback``; that module imports
Stable-Baselines3) hooks the model's preferences for the wrapper during training and
makes the model learn from the executed action.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from shieldkit.agents.tabular import AgentConfig
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.learner import Learner, RandomLearner, TabularLearner
from shieldkit.learners.preferences import ModelPreferences
from shieldkit.learners.recorder import EpisodeRecorder, TimedShieldWrapper
from shieldkit.learners.sb3 import ALGORITHMS, SB3Learner

#: Every name :func:`make_learner` knows.
LEARNERS = ("random", "tabular", *ALGORITHMS)

_TABULAR = ("agent", "state_index", "n_states")


def make_learner(name: str, **params: Any) -> Learner:
    """A learner by name.

    Parameters
    ----------
    name : {"random", "tabular", "dqn", "ppo", "a2c", "maskable-ppo"}
    **params
        ``"random"``: none. ``"tabular"``: ``agent`` (an
        :class:`~shieldkit.agents.tabular.AgentConfig`), ``state_index``, ``n_states``,
        or the fields of ``AgentConfig`` themselves (``algorithm="q-learning"``,
        ``alpha=0.2``, ...). SB3 learners: those of
        :class:`~shieldkit.learners.sb3.SB3Learner` (``policy``, ``preferences``,
        ``threads``) and of the algorithm's constructor.

    Returns
    -------
    Learner

    Raises
    ------
    InvalidInputError
        An unknown name (the message lists the valid ones) or parameter.
    ImportError
        An SB3 learner without Stable-Baselines3: ``pip install 'shieldkit[sb3]'``.

    Examples
    --------
    >>> make_learner("tabular", algorithm="q-learning").agent.algorithm
    'q-learning'
    """
    if not isinstance(name, str) or name.lower() not in LEARNERS:
        raise InvalidInputError(f"name == {name!r}, must be one of {list(LEARNERS)}")
    name = name.lower()
    if name == "random":
        if params:
            raise InvalidInputError(f"params == {params!r}: the random learner takes none")
        return RandomLearner()
    if name == "tabular":
        fields = {f.name for f in dataclasses.fields(AgentConfig)}
        unknown = sorted(set(params) - fields - set(_TABULAR))
        if unknown:
            raise InvalidInputError(f"params == {params!r}: the tabular learner does not "
                                    f"take {unknown} (valid: {sorted(fields | set(_TABULAR))})")
        config = {k: v for k, v in params.items() if k in fields}
        if config and params.get("agent") is not None:
            raise InvalidInputError(f"params == {params!r}: give agent=AgentConfig(...) or "
                                    f"its fields, not both")
        agent = AgentConfig(**config) if config else params.get("agent")
        return TabularLearner(agent, params.get("state_index"), params.get("n_states"))
    return SB3Learner(name, **params)


__all__ = ["ALGORITHMS", "LEARNERS", "EpisodeRecorder", "Learner", "ModelPreferences",
           "RandomLearner", "SB3Learner", "TabularLearner", "TimedShieldWrapper",
           "make_learner"]
