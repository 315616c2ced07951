"""The README stays true: its Python blocks run and print what their comments say, and
its two commands are the ones CI runs."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def expected_output(block: str) -> list[str]:
    """The ``# ...`` comment of each ``print(...)`` line: what the line prints."""
    return [line.split("# ", 1)[1].strip() for line in block.splitlines()
            if line.startswith("print(") and "# " in line]


def test_there_are_blocks_to_check():
    assert len(BLOCKS) >= 2
    assert all(expected_output(block) for block in BLOCKS)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_python_block_prints_what_it_says(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a block may write files (episode.gif)
    block = BLOCKS[index]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, f"README.md block {index}", "exec"), {"__name__": "readme"})
    assert out.getvalue().splitlines() == expected_output(block)


def test_the_test_command_is_what_ci_runs():
    commands = re.findall(r"```bash\n(.*?)\n```", README, flags=re.S)
    assert "pip install -e . && shieldkit reproduce cliff --out runs/cliff" in commands
    test_command = next(c for c in commands if "pytest" in c)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    install, run = test_command.split(" && ")
    # CI runs the two halves as timed steps, in this order, spells pip as python -m pip
    # and installs within its lock (the only difference from the user's command).
    steps = [line for line in ci.splitlines() if line.startswith("step ")]
    assert install.startswith("pip install ")
    locked = install.replace("pip install ", "pip install -c .ci/constraints.txt ", 1)
    assert steps[0].endswith(f"python -m {locked}")
    assert steps[1].endswith(f" {run}")
