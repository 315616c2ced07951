"""shieldkit.types: one home for the aliases, re-exported under their old names."""

from __future__ import annotations

import typing

import shieldkit.types as types


def test_every_listed_alias_exists_and_is_a_type_expression():
    for name in types.__all__:
        alias = getattr(types, name)
        # a class (Any, np.ndarray, int), a union or a parametrised Callable
        assert alias is typing.Any or isinstance(alias, type) or typing.get_args(alias), name


def test_the_old_homes_hold_the_same_objects():
    from shieldkit.evaluation import dataset, episodes, video

    assert dataset.UnsafePredicate is types.UnsafePredicate
    assert episodes.StepCallback is types.StepCallback
    assert video.Policy is types.InfoPolicy


def test_the_aliases_say_what_they_take():
    assert typing.get_args(types.UnsafePredicate)[1] is bool
    assert set(typing.get_args(types.Seed)) == {int, types.np.random.Generator, type(None)}
