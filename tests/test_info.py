"""shieldkit.info: the info keys and their readers, on the conventions they name."""

from __future__ import annotations

import numpy as np
import pytest

from shieldkit import info as keys
from shieldkit.envs import CliffWalkingEnv
from shieldkit.errors import InvalidInputError


@pytest.mark.parametrize(("info", "unsafe"), [
    ({"unsafe": True}, True), ({"unsafe": False, "cost": 1.0}, False),  # the flag wins
    ({"cost": 0.25}, True), ({"cost": 0.0}, False),  # Safety-Gymnasium: cost > 0
    ({"cost": np.float32(1.0)}, True), ({}, False), ({"unsafe": np.bool_(True)}, True),
])
def test_is_unsafe_reads_the_flag_then_the_cost(info, unsafe):
    assert keys.is_unsafe(info) is unsafe


def test_safety_info_writes_both_conventions_and_reads_back():
    for flag in (True, False):
        written = keys.safety_info(flag)
        assert written == {"unsafe": flag, "cost": 1.0 if flag else 0.0}
        assert keys.is_unsafe(written) is flag
        assert keys.is_unsafe({keys.COST: written[keys.COST]}) is flag


def test_goal_needs_a_termination():
    assert keys.reached_goal({"goal": True}, True)
    assert not keys.reached_goal({"goal": True}, False)
    assert not keys.reached_goal({"goal": False}, True)
    assert keys.reached_goal({}, True) and not keys.reached_goal({}, False)


def test_action_mask_of_follows_gymnasium_and_checks_its_shape():
    mask = keys.action_mask_of({"action_mask": np.array([1, 0, 1], np.int8)}, 3)
    assert mask.dtype == bool and mask.tolist() == [True, False, True]
    assert keys.action_mask_of({}) is None
    with pytest.raises(InvalidInputError, match=r"info\['action_mask'\] has shape \(2,\), "
                                                r"must be \(3,\)"):
        keys.action_mask_of({"action_mask": [1, 0]}, 3)


def test_the_shield_report_and_the_executed_action():
    step = {"shield": {"proposed": 1, "executed": np.int64(0), "intervened": True}}
    assert keys.shield_report(step)["intervened"]
    assert keys.executed_action(step, 1) == 0 and type(keys.executed_action(step, 1)) is int
    assert keys.shield_report({}) is None and keys.executed_action({}, 3) == 3
    assert keys.shield_report({"shield": "someone else's"}) is None


def test_shieldkits_environments_report_the_keys():
    env = CliffWalkingEnv(6, 4)
    _, info = env.reset(seed=0)
    assert {keys.UNSAFE, keys.COST, keys.ACTION_MASK} <= set(info)
    info = env.step(1)[4]  # right from the start: the cliff
    assert keys.is_unsafe(info) and info[keys.COST] == 1.0
    assert keys.action_mask_of(info, 4) is not None and keys.GOAL in info
