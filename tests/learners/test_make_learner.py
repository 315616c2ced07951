"""make_learner: names, parameters, the missing-dependency message."""

from __future__ import annotations

import builtins
import pickle

import pytest

from shieldkit.agents.tabular import AgentConfig
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.learner import Learner, RandomLearner, TabularLearner
from shieldkit.learners import LEARNERS, make_learner


def test_every_name_builds_a_picklable_learner():
    pytest.importorskip("sb3_contrib")
    for name in LEARNERS:
        learner = make_learner(name)
        assert isinstance(learner, Learner)
        again = pickle.loads(pickle.dumps(learner))
        assert repr(again) == repr(learner)


def test_an_unknown_name_lists_the_valid_ones():
    with pytest.raises(InvalidInputError, match=r"'sac'.*'random', 'tabular', 'dqn'"):
        make_learner("sac")


def test_tabular_takes_agent_config_fields_or_a_config():
    learner = make_learner("tabular", algorithm="q-learning", alpha=0.2)
    assert isinstance(learner, TabularLearner)
    assert learner.agent == AgentConfig(algorithm="q-learning", alpha=0.2)
    assert make_learner("tabular", agent=AgentConfig(gamma=0.9)).agent.gamma == 0.9
    with pytest.raises(InvalidInputError, match="not both"):
        make_learner("tabular", agent=AgentConfig(), alpha=0.2)
    with pytest.raises(InvalidInputError, match="lr"):
        make_learner("tabular", lr=0.2)


def test_random_takes_no_parameters():
    assert isinstance(make_learner("Random"), RandomLearner)
    with pytest.raises(InvalidInputError, match="takes none"):
        make_learner("random", seed=1)


def test_missing_sb3_says_how_to_install(monkeypatch):
    real_import = builtins.__import__

    def no_sb3(name, *args, **kwargs):
        if name.split(".")[0] in ("stable_baselines3", "sb3_contrib"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_sb3)
    with pytest.raises(ImportError, match=r"pip install 'shieldkit\[sb3\]'"):
        make_learner("dqn")
    with pytest.raises(ImportError, match=r"pip install 'shieldkit\[sb3\]'"):
        make_learner("maskable-ppo")
