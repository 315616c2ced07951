"""Risk maps: the blocked sets they draw are the shields' own, on figures that leave the
user's matplotlib setup alone."""

from __future__ import annotations

import sys

import matplotlib
import numpy as np
import pytest
from matplotlib.image import AxesImage
from matplotlib.quiver import Quiver

from shieldkit import EffectPredictor, OraclePredictor, Shield
from shieldkit.envs.cartpole import CartPoleModel, CartPoleParams
from shieldkit.envs.cliff_walking import DOWN, RIGHT, UP, CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.risk_maps import (
    AGREE,
    FALSE_BLOCK,
    FALSE_PERMIT,
    cartpole_risk_grid,
    choices,
    cliff_blocked,
    plot_cartpole_risk_map,
    plot_cliff_risk_map,
)
from shieldkit.features import Identity

GRID = CliffGrid(6, 4)


class _Pairs(EffectPredictor):
    """Risk 1 on the given (cell, action) pairs, 0 elsewhere (a stand-in learned shield)."""

    def __init__(self, pairs=()):
        self.pairs = pairs

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        pairs = set(self.pairs)
        return np.array([float((int(s), int(a)) in pairs) for s, a in
                         zip(states[:, 0], actions, strict=True)])


def pair_shield(pairs):
    predictor = _Pairs(pairs).fit(np.zeros((4, 1)), np.arange(4), np.zeros(4))
    return Shield(predictor, features=GridFeatures(6, 4, "index"), precompute=False)


def oracle():
    return Shield(OraclePredictor(CliffWalkingModel(6, 4)), features=GridFeatures(6, 4, "index"))


def test_cliff_blocked_is_the_shields_blocked_set():
    blocked = cliff_blocked(oracle(), GRID)
    assert blocked.shape == (24, 4) and blocked.dtype == bool
    want = np.zeros((24, 4), dtype=bool)
    want[18, RIGHT] = True  # the start, towards the cliff
    want[[13, 14, 15, 16], DOWN] = True  # above the cliff cells
    assert (blocked == want).all()
    # a pair the shield blocks shows as blocked; an unavailable move never does
    blocked = cliff_blocked(pair_shield([(7, UP), (0, UP)]), GRID)
    assert blocked[7, UP] and not blocked[0, UP] and blocked.sum() == 1


def test_cliff_risk_map_draws_each_kind_of_arrow(tmp_path):
    backend = matplotlib.get_backend()
    had_pyplot = "matplotlib.pyplot" in sys.modules
    learned = pair_shield([(7, UP), (13, DOWN), (14, DOWN), (15, DOWN), (18, RIGHT)])
    path = tmp_path / "cliff.png"
    fig = plot_cliff_risk_map({"learned": learned, "oracle": oracle()}, GRID, path,
                              reference="oracle")
    assert path.read_bytes()[:4] == b"\x89PNG"
    learned_ax, oracle_ax = fig.axes
    arrows = {tuple(np.round(q.get_facecolor()[0][:3], 3)): q.N for q in learned_ax.collections
              if isinstance(q, Quiver)}
    rgb = {name: tuple(np.round(matplotlib.colors.to_rgb(c), 3))
           for name, c in (("agree", AGREE), ("false block", FALSE_BLOCK),
                           ("false permit", FALSE_PERMIT))}
    assert arrows == {rgb["agree"]: 4, rgb["false block"]: 1, rgb["false permit"]: 1}
    assert [q.N for q in oracle_ax.collections if isinstance(q, Quiver)] == [5]
    assert learned_ax.get_title() == "learned: 5 blocked moves"
    assert matplotlib.get_backend() == backend
    assert had_pyplot or "matplotlib.pyplot" not in sys.modules  # drawn without pyplot


def test_cartpole_risk_grid_matches_the_one_step_oracle():
    """The one-step oracle blocks both actions exactly where the next angle,
    theta + dt * theta_dot, is beyond the unsafe angle."""
    shield = Shield(OraclePredictor(CartPoleModel()), features=Identity(4))
    rg = cartpole_risk_grid(shield, theta=(-0.6, 0.6), theta_dot=(-3.0, 3.0),
                            resolution=(31, 21))
    assert rg.theta.shape == (31,) and rg.theta_dot.shape == (21,)
    assert rg.risk.shape == rg.blocked.shape == (2, 21, 31)
    params = CartPoleParams()
    nxt = rg.theta[None, :] + params.dt * rg.theta_dot[:, None]
    want = np.abs(nxt) > params.unsafe_angle
    assert (rg.blocked[0] == want).all() and (rg.blocked[1] == want).all()
    assert want.any() and not want.all()
    assert (choices(rg.blocked)[want] == 3).all() and (choices(rg.blocked)[~want] == 0).all()


def test_choices_codes():
    blocked = np.array([[True, False, True, False], [False, True, True, False]])
    assert choices(blocked).tolist() == [1, 2, 3, 0]
    with pytest.raises(InvalidInputError, match=r"must be \(2, \.\.\.\)"):
        choices(np.zeros((3, 4), dtype=bool))


def test_cartpole_risk_map_images_are_the_risks(tmp_path):
    backend = matplotlib.get_backend()
    shield = Shield(OraclePredictor(CartPoleModel()), features=Identity(4))
    grid = {"theta": (-0.5, 0.5), "theta_dot": (-2.0, 2.0), "resolution": (11, 7)}
    path = tmp_path / "cart.png"
    fig = plot_cartpole_risk_map({"a": shield, "b": shield}, path, **grid)
    assert path.read_bytes()[:4] == b"\x89PNG"
    rg = cartpole_risk_grid(shield, **grid)
    images = [[im for im in ax.get_images() if isinstance(im, AxesImage)] for ax in fig.axes
              if ax.get_images()]
    assert len(images) == 6  # 2 shields x (2 actions + the choices row)
    risk_rows = [im[0].get_array() for im in images[:4]]
    for array, want in zip(risk_rows, [rg.risk[0], rg.risk[0], rg.risk[1], rg.risk[1]],
                           strict=True):
        assert (np.asarray(array) == want).all()
    assert (np.asarray(images[4][0].get_array()) == choices(rg.blocked)).all()
    assert matplotlib.get_backend() == backend


def test_risk_maps_check_their_arguments():
    with pytest.raises(InvalidInputError, match="shield == 3, must be a Shield"):
        cartpole_risk_grid(3)
    shield = Shield(OraclePredictor(CartPoleModel()), features=Identity(4))
    with pytest.raises(InvalidInputError, match=r"theta == \(1\.0, -1\.0\), must be finite"):
        cartpole_risk_grid(shield, theta=(1.0, -1.0))
    with pytest.raises(InvalidInputError, match="resolution\\[0\\] == 1, must be >= 2"):
        cartpole_risk_grid(shield, resolution=(1, 5))
    with pytest.raises(InvalidInputError, match="shields == \\{\\}, must be a non-empty"):
        plot_cartpole_risk_map({})
    with pytest.raises(InvalidInputError, match="reference == 'x', must be one of"):
        plot_cliff_risk_map({"o": oracle()}, GRID, reference="x")
    with pytest.raises(InvalidInputError, match="grid == 6, must be a CliffGrid"):
        cliff_blocked(oracle(), 6)
    with pytest.raises(InvalidInputError, match="shield has 2 actions"):
        cliff_blocked(shield, GRID)
