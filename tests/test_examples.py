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
    assert png.read_bytes()[:4] == b"\x89PNG" and f"figure: {png}" in out


def test_custom_predictor(monkeypatch, capsys):
    run_example("custom_predictor.py", ["--k", "1", "--episodes", "10"], monkeypatch)
    out = capsys.readouterr().out
    assert "false permits" in out and "saved and reloaded" in out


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
