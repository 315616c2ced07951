"""Every example runs as ``python examples/<name>.py`` (here in-process, with tiny
arguments, through ``runpy`` so that ``if __name__ == "__main__"`` is exercised)."""

from __future__ import annotations

import importlib.util
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, args: list[str], monkeypatch) -> None:
    path = EXAMPLES / name
    monkeypatch.setattr(sys, "argv", [str(path), *args])
    runpy.run_path(str(path), run_name="__main__")


def test_quickstart(monkeypatch, capsys):
    run_example("quickstart.py", ["--steps", "300", "--epochs", "100"], monkeypatch)
    out = capsys.readouterr().out
    assert "0 with it" in out


def test_compare_cliff(monkeypatch, capsys, tmp_path):
    png = tmp_path / "cliff.png"
    run_example("compare_cliff.py", ["--seeds", "2", "--episodes", "3", "--max-steps", "20",
                                     "--epochs", "50", "--out", str(png)], monkeypatch)
    out = capsys.readouterr().out
    for name in ("| none |", "| ca-mlp |", "| ca-mlp-absolute |", "| table |", "| oracle |"):
        assert name in out
    # A path outside the working directory (the docs gallery's) is printed by its name.
    assert png.read_bytes()[:4] == b"\x89PNG" and "figure: cliff.png\n" in out
    assert str(tmp_path) not in out


def test_custom_predictor(monkeypatch, capsys):
    run_example("custom_predictor.py", ["--k", "1", "--episodes", "10"], monkeypatch)
    out = capsys.readouterr().out
    assert "false permits" in out
    assert "saved and reloaded: knn.npz (in a temporary directory)" in out


def test_wrap_gymnasium_env(monkeypatch, capsys):
    run_example("wrap_gymnasium_env.py", ["--steps", "800", "--num-envs", "2"], monkeypatch)
    out = capsys.readouterr().out
    assert "0 with it" in out and ": 0 falls" in out


def test_maskable_learner_without_sb3_contrib(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)  # import fails as if absent
    run_example("maskable_learner.py", ["--timesteps", "64"], monkeypatch)
    assert "needs sb3-contrib" in capsys.readouterr().err


def test_maskable_learner(monkeypatch, capsys):
    pytest.importorskip("sb3_contrib", reason="optional: pip install sb3-contrib")
    run_example("maskable_learner.py", ["--timesteps", "128", "--n-steps", "64"],
                monkeypatch)
    assert "0 falls, 0 shield interventions" in capsys.readouterr().out


def test_formal_frozenlake(monkeypatch, capsys):
    run_example("formal_frozenlake.py", ["--episodes", "60"], monkeypatch)
    out = capsys.readouterr().out
    assert "winning region: 0.0% of 60 random episodes fell" in out  # sure safety
    if importlib.util.find_spec("stormpy") is not None:
        assert "Storm, horizon 10: max |difference| over every (state, action) 0.0e+00" in out
    none = float(out.split("none: ")[1].split("%")[0])
    assert none > 50.0  # a random agent falls in most episodes without a shield


def test_render_shielded_episode(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)  # a path inside the working directory is printed relative
    run_example("render_shielded_episode.py",
                ["--out-dir", "pictures", "--max-steps", "12", "--epochs", "5",
                 "--collect-episodes", "5", "--cartpole-shield", "ca-mlp-h",
                 "--map-resolution", "15"], monkeypatch)
    out = capsys.readouterr().out
    assert "Cliff Walking: 12 steps" in out and "cart-pole (ca-mlp-h)" in out
    pictures = tmp_path / "pictures"
    for name in ("cliff_shielded_episode.gif", "cartpole_shielded_episode.gif"):
        assert (pictures / name).read_bytes()[:6] == b"GIF89a"
        assert f"-> pictures/{name}\n" in out
    for name in ("cliff_risk_map.png", "cartpole_risk_map.png"):
        assert (pictures / name).read_bytes()[:4] == b"\x89PNG"
        assert f"-> pictures/{name}\n" in out
    assert str(tmp_path) not in out


def test_shield_sb3_agent(monkeypatch, capsys):
    pytest.importorskip("stable_baselines3", reason="optional: pip install 'shieldkit[sb3]'")
    run_example("shield_sb3_agent.py", ["--steps", "300"], monkeypatch)
    out = capsys.readouterr().out
    assert "DQN   shielded, 300 steps: 0 falls" in out
    falls = int(out.split("unshielded, 300 steps: ")[1].split(" falls")[0])
    assert falls > 0  # an exploring DQN falls without the shield


def test_cartpole_dqn(monkeypatch, capsys, tmp_path):
    pytest.importorskip("stable_baselines3", reason="optional: pip install 'shieldkit[sb3]'")
    import json

    run_example("cartpole_dqn.py", ["--seeds", "2", "--steps", "200", "--jobs", "1",
                                    "--quiet", "--out", str(tmp_path)], monkeypatch)
    out = capsys.readouterr().out
    assert "| ca-mlp-h | unsafe |" in out and "Welch t" in out
    assert out.rstrip().endswith("wrote results.json")  # by name: --out is not under the cwd
    data = json.loads((tmp_path / "results.json").read_text())
    assert sorted(data["shields"]) == ["ca-mlp-h", "none"] and len(data["seeds"]) == 2


def test_minigrid_ca(monkeypatch, capsys):
    pytest.importorskip("minigrid")
    run_example("minigrid_ca.py", ["--collect", "30", "--episodes", "2"], monkeypatch)
    out = capsys.readouterr().out
    assert "front cell   lava: risk per action [0. 0. 1. 0. 0. 0. 0.]" in out
    assert out.count("with it") == 3 and out.count(" 0 with it") == 3


def test_ca_any_env(monkeypatch, capsys, tmp_path):
    png = tmp_path / "curve.png"
    run_example("ca_any_env.py", ["--collect-episodes", "12", "--episodes", "30",
                                  "--epochs", "30", "--figure", str(png)], monkeypatch)
    out = capsys.readouterr().out
    assert "collected on 4x4: 12 episodes" in out and "verified on 8x8:" in out
    falls = {name: int(out.split(f"8x8, {name}: ")[1].split(" falls")[0])
             for name in ("none", "ca")}
    spent = int(out.split("collected on 4x4: 12 episodes, ")[1].split(" steps, ")[1]
                .split(" falls")[0])
    assert f"the CA cost {spent} falls on 4x4 and saved {falls['none'] - falls['ca']}" in out
    assert "| 12 |" in out.split("| collection episodes |")[1]  # the curve's last point
    assert png.read_bytes()[:4] == b"\x89PNG" and "figure: curve.png\n" in out
