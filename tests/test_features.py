"""BoxFeatures and DictFeatures: shapes, validation against the space, errors that name
the argument, and a shield saved with them loads with the same map and decisions."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from shieldkit import LookupTablePredictor, Shield, load_shield
from shieldkit.discretize import Boxes
from shieldkit.errors import InvalidInputError
from shieldkit.features import BoxFeatures, DictFeatures, FeatureMap

BOX = spaces.Box(low=np.array([-2.4, -3.0, -np.pi, -4.0]),
                 high=np.array([2.4, 3.0, np.pi, 4.0]), dtype=np.float64)
IMAGE = spaces.Box(0, 255, (2, 3), dtype=np.uint8)
DICT = spaces.Dict({"pos": spaces.Box(-1, 1, (2,)), "cell": spaces.Discrete(16),
                    "nearby": spaces.MultiBinary(4), "free": spaces.Box(-np.inf, np.inf, (1,))})


def test_box_identity_selection_and_scaling():
    x = np.array([[1.2, -3.0, np.pi / 2, 2.0], [0.0, 3.0, 0.0, -4.0]])
    identity = BoxFeatures.from_space(BOX)
    assert identity.n_features == 4 and identity.transform(x).tolist() == x.tolist()
    picked = BoxFeatures.from_space(BOX, dims=[3, 2])
    assert picked.transform(x).tolist() == x[:, [3, 2]].tolist()
    scaled = BoxFeatures.from_space(BOX, dims=[0, 3], scale=True)
    assert np.allclose(scaled.transform(x), [[0.75, 0.75], [0.5, 0.0]])
    assert np.allclose(scaled(x[0]), [0.75, 0.75]) and scaled(x[0]).shape == (2,)


def test_box_flattens_multi_dimensional_observations():
    features = BoxFeatures.from_space(IMAGE, dims=[0, 5], scale=True)
    obs = np.arange(6, dtype=np.uint8).reshape(2, 3) * 51  # 0, 51, ..., 255
    assert features(obs).tolist() == [0.0, 1.0]
    assert features.transform(np.stack([obs, obs])).shape == (2, 2)
    assert BoxFeatures.from_space(IMAGE).n_features == 6


@pytest.mark.parametrize("build, match", [
    (lambda: BoxFeatures.from_space(BOX, dims=[4]), r"dims\[0\] == 4, must be <= 3"),
    (lambda: BoxFeatures.from_space(BOX, dims=[]), "dims == \\[\\]"),
    (lambda: BoxFeatures.from_space(DICT), "space == Dict"),
    (lambda: BoxFeatures.from_space(spaces.Box(-np.inf, np.inf, (3,)), dims=[0, 2],
                                    scale=True), r"infinite at flattened entries \[0, 2\]"),
    (lambda: BoxFeatures((2,), low=[0, 0]), "pass both or neither"),
    (lambda: BoxFeatures((2,), low=[0, 1], high=[1, 1]), r"low\[1\] == 1.0 and high\[1\]"),
    (lambda: BoxFeatures((2,), low=[0], high=[1]), "low has 1 entries, expected n_features == 2"),
    (lambda: BoxFeatures((0,)), r"shape\[0\] == 0"),
])
def test_box_errors_name_the_argument(build, match):
    with pytest.raises(InvalidInputError, match=match):
        build()


def test_box_rejects_observations_of_another_shape():
    features = BoxFeatures.from_space(BOX)
    with pytest.raises(InvalidInputError, match=r"observations have shape \(3, 3\)"):
        features.transform(np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match=r"observation has shape \(5,\)"):
        features(np.zeros(5))


def test_dict_selects_and_flattens_keys_in_the_given_order():
    features = DictFeatures.from_space(DICT, keys=["nearby", "pos", "cell"])
    assert features.n_features == 7
    obs = {"pos": np.array([0.5, -0.5]), "cell": 9, "nearby": np.array([1, 0, 0, 1]),
           "free": np.array([7.0])}
    assert features(obs).tolist() == [1, 0, 0, 1, 0.5, -0.5, 9]
    batch = {"pos": np.zeros((3, 2)), "cell": np.arange(3), "nearby": np.ones((3, 4))}
    assert features.transform(batch).shape == (3, 7)
    assert features.transform([obs, obs]).tolist() == [features(obs).tolist()] * 2
    # every key, in the space's (sorted) order
    assert DictFeatures.from_space(DICT).keys == ["cell", "free", "nearby", "pos"]


@pytest.mark.parametrize("build, match", [
    (lambda: DictFeatures.from_space(DICT, keys=["pos", "vel"]),
     r"keys\[1\] == 'vel' is not a key of the space"),
    (lambda: DictFeatures.from_space(BOX), "space == Box"),
    (lambda: DictFeatures.from_space(DICT, keys="pos"), "keys == 'pos', must be a list"),
    (lambda: DictFeatures.from_space(spaces.Dict({"inner": DICT})),
     r"keys\[0\] == 'inner' is a Dict"),
    (lambda: DictFeatures(["a", "a"], [(1,), (1,)]), "non-empty and distinct"),
    (lambda: DictFeatures(["a"], [(1,), (2,)]), "one shape per key"),
])
def test_dict_errors_name_the_argument(build, match):
    with pytest.raises(InvalidInputError, match=match):
        build()


def test_dict_rejects_observations_without_a_key_or_of_another_shape():
    features = DictFeatures.from_space(DICT, keys=["pos"])
    with pytest.raises(InvalidInputError, match="no key 'pos'"):
        features.transform({"cell": np.arange(2)})
    with pytest.raises(InvalidInputError, match=r"observations\['pos'\] has shape \(2, 3\)"):
        features.transform({"pos": np.zeros((2, 3))})
    with pytest.raises(InvalidInputError, match="must be a dict"):
        features(np.zeros(2))
    with pytest.raises(InvalidInputError, match="no key 'pos'"):
        features.transform([{"cell": 1}])


@pytest.mark.parametrize("features, observation", [
    (BoxFeatures.from_space(BOX, dims=[2, 3], scale=True), np.array([0.0, 0.0, 0.3, -1.0])),
    (DictFeatures.from_space(DICT, keys=["pos"]),
     {"pos": np.array([0.3, -0.9]), "cell": 1, "nearby": np.zeros(4), "free": np.zeros(1)}),
])
def test_a_saved_shield_keeps_the_map(features, observation, tmp_path):
    rng = np.random.default_rng(0)
    states = rng.uniform(-1, 1, (200, 2))
    actions = rng.integers(0, 2, 200)
    unsafe = (states[:, 0] > 0.2) & (actions == 1)
    table = LookupTablePredictor(Boxes(low=[-1, -1], high=[1, 1], bins=[5, 5]), n_actions=2)
    shield = Shield(table.fit(states, actions, unsafe), features=features)
    shield.save(tmp_path / "shield.npz")
    loaded = load_shield(tmp_path / "shield.npz")
    assert isinstance(loaded.features, FeatureMap)
    assert type(loaded.features) is type(features) and loaded.features == features
    assert loaded.features.to_config() == features.to_config()
    assert loaded.action_mask(observation).tolist() == shield.action_mask(observation).tolist()
