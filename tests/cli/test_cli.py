"""The ``shieldkit`` command: one clear line per input error, before any computation."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from shieldkit.cli import main


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, f"expected one line, got:\n{err}"
    return err


@pytest.mark.parametrize("argv, message", [
    (["reproduce", "cliff", "--seeds", "abc"], "argument --seeds: 'abc' is not an int >= 1"),
    (["reproduce", "cliff", "--seeds", "0"], "argument --seeds: '0' is not an int >= 1"),
    (["reproduce", "cliff", "--jobs", "0"], "argument --jobs: '0' must be an int >= 1, or -1"),
    (["reproduce", "cliff", "--jobs", "-2"], "argument --jobs: '-2' is not an int >= 1, or -1"),
    (["reproduce", "cliff", "--root-seed", "x"],
     "argument --root-seed: 'x' is not an int >= 0 and < 2**63"),
    (["reproduce", "cliff", "--root-seed", "-1"],
     "argument --root-seed: '-1' is not an int >= 0 and < 2**63"),
    (["reproduce", "maze"], "argument env: invalid choice: 'maze'"),
    (["verify", "cliff", "--threshold", "1.5"],
     "argument --threshold: '1.5' is not a number in [0, 1]"),
    (["verify", "cartpole", "--samples", "-1"], "argument --samples: '-1' is not an int >= 1"),
    (["verify", "cliff", "--shield", "/no/such/file.npz"],
     "argument --shield: '/no/such/file.npz' is not an existing file"),
])
def test_bad_arguments_give_one_line_naming_the_argument(capsys, argv, message):
    err = _error(capsys, argv)
    assert message in err
    assert "_positive_int" not in err and "Traceback" not in err


def test_out_that_is_a_file_fails_before_any_computation(tmp_path, capsys):
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    start = time.perf_counter()
    err = _error(capsys, ["reproduce", "cliff", "--out", str(existing)])
    assert time.perf_counter() - start < 1.0  # nothing was collected, fitted or trained
    assert f"--out == '{existing}' is an existing file" in err
    assert existing.read_text() == "keep me"


def test_out_that_cannot_be_written_fails_at_once(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    err = _error(capsys, ["reproduce", "cliff", "--out", str(blocker / "sub")])
    assert f"--out == '{blocker / 'sub'}' lies under '{blocker}', which is a file" in err


def test_verify_cliff_rejects_cartpole_only_flags(capsys):
    err = _error(capsys, ["verify", "cliff", "--certify"])
    assert "--certify and --horizon apply to cartpole only" in err


def test_bench_says_where_it_moved(capsys):
    assert main(["bench"]) == 2
    assert "python -m tests.benchmarks.report" in capsys.readouterr().err


def test_the_console_script_and_module_run():
    result = subprocess.run([sys.executable, "-m", "shieldkit", "reproduce", "--help"],
                            capture_output=True, text=True, check=True)
    assert "--seeds" in result.stdout


def test_version_prints_the_package_version(capsys):
    import shieldkit
    from shieldkit.cli import main

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"shieldkit {shieldkit.__version__}"
