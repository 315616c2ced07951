"""The faults people meet on the command line end in one line, with distinct exit
statuses (0 success, 1 false permits, 2 bad input, 3 a bug, 130 interrupted), and an
output folder never mixes two runs (issue 17, item 3).

Most tests stand a stub in for the reproduction (``shieldkit.experiments.reproduce.run``)
or for the verification, so that they check the command's checks and folder protocol
without computing; the Ctrl-C test runs a real reproduction in a subprocess and signals
its process group, as a terminal does.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from shieldkit import OraclePredictor, Shield
from shieldkit.cli import main
from shieldkit.envs import CliffWalkingModel, GridFeatures
from shieldkit.errors import InvalidInputError
from shieldkit.experiments.reproduce import CliffConfig, planned_runs

ROOT = Path(__file__).resolve().parents[2]
#: The runs of ``--seeds 1`` (none, ca-mlp, ca-mlp-absolute, ca-mlp-normalised, table,
#: oracle).
RUNS_1 = planned_runs(CliffConfig(seeds=1))


def _status(capsys, argv) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``shieldkit argv``, whether the parser exits or
    ``main`` returns."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _one_line(err: str) -> str:
    assert err.count("\n") == 1 and err.endswith("\n"), f"expected one line, got:\n{err}"
    assert "Traceback" not in err
    return err.strip()


@pytest.fixture
def no_work(monkeypatch):
    """Any computation fails the test: the reproduction, the shields of `verify`, the
    verification itself."""
    def work(*args, **kwargs):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr("shieldkit.experiments.reproduce.run", work)
    monkeypatch.setattr("shieldkit.experiments.shields.reproduction_shields", work)
    monkeypatch.setattr("shieldkit.verification.verify", work)


class _StubResults:
    """What the CLI needs of a reproduction's results; ``write`` writes results.json, a
    summary and a figure that carry ``tag``."""

    def __init__(self, tag: str, fail_after_results: bool = False) -> None:
        self.tag = tag
        self.fail_after_results = fail_after_results
        self.comparison = SimpleNamespace(seeds=[0])

    def write(self, out):
        out = Path(out)
        paths = {"results": out / "results.json"}
        paths["results"].write_text(json.dumps({"tag": self.tag}))
        if self.fail_after_results:
            raise KeyboardInterrupt
        for kind, name in (("summary", "summary.md"), ("figure", "cliff_reward_unsafe.png")):
            paths[kind] = out / name
            paths[kind].write_text(self.tag)
        return paths


@pytest.fixture
def stub_run(monkeypatch):
    """Replace the reproduction: keep ``kept`` checkpoint files (or raise ``raises``
    after keeping them), then return :class:`_StubResults`. Records each call's
    ``run.json`` as it was when the run started."""
    def configure(tag="new", kept=2, raises=None, fail_after_results=False):
        calls = []

        def run(config, *, jobs, progress, checkpoint_dir):
            folder = Path(checkpoint_dir).parent
            calls.append(json.loads((folder / "run.json").read_text()))
            for i in range(kept):
                (Path(checkpoint_dir) / f"none__{i}__key.json").write_text("{}")
            if raises is not None:
                raise raises
            return _StubResults(tag, fail_after_results)

        monkeypatch.setattr("shieldkit.experiments.reproduce.run", run)
        return calls

    return configure


def _reproduce(out, *extra):
    return ["reproduce", "cliff", "--seeds", "1", "--episodes", "2", "--jobs", "1",
            "--quiet", "--out", str(out), *extra]


# --------------------------------------------------------------------------- Ctrl-C
@pytest.mark.skipif(not hasattr(os, "killpg"), reason="signals a process group (POSIX)")
def test_ctrl_c_during_reproduce_is_one_line_and_the_rerun_resumes(tmp_path, capsys,
                                                                  stub_run):
    """A real run in a subprocess, interrupted as a terminal does (SIGINT to the process
    group, workers included) once a run is kept: status 130, one line with the number
    of runs kept and the command that resumes; that command says it reuses them (the
    reproduction itself stubbed: test_reproduce.py checks that a rerun reuses the kept
    runs, tests/evaluation/test_compare.py that an interrupted comparison resumes)."""
    out = tmp_path / "run"
    argv = ["reproduce", "cliff", "--seeds", "1", "--episodes", "400", "--jobs", "2",
            "--quiet", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    process = subprocess.Popen([sys.executable, "-m", "shieldkit", *argv], cwd=tmp_path,
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("checkpoints/*.json")):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no run was kept within 60 s"
            time.sleep(0.01)
        os.killpg(process.pid, signal.SIGINT)
        stdout, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, (stdout, stderr)
    line = _one_line(stderr)
    kept = sorted(out.glob("checkpoints/*.json"))
    match = re.fullmatch(r"shieldkit reproduce: interrupted: (\d+) of (\d+) runs finished "
                         r"and kept in (.+); resume with: (shieldkit .+)", line)
    assert match, line
    assert int(match[1]) == len(kept) >= 1 and int(match[2]) == RUNS_1 > len(kept)
    assert match[3] == str(out / "checkpoints")
    assert not (out / "results.json").exists()  # nothing written from a partial run
    resume = shlex.split(match[4])
    assert resume[0] == "shieldkit" and resume[1:] == argv

    calls = stub_run(kept=0)
    code, printed, err = _status(capsys, resume[1:])
    assert code == 0 and len(calls) == 1
    assert err == f"resuming: {len(kept)} of {RUNS_1} runs reused from {out}\n"
    assert sorted(out.glob("checkpoints/*.json")) == kept
    assert f"results: {out / 'results.json'}" in printed


def test_ctrl_c_before_any_run_finished_says_so(tmp_path, capsys, stub_run):
    stub_run(kept=0, raises=KeyboardInterrupt)
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 130
    assert _one_line(err).startswith(f"shieldkit reproduce: interrupted: 0 of {RUNS_1} runs "
                                     f"finished and kept in {tmp_path / 'checkpoints'}")


def test_the_resume_command_never_discards_the_kept_runs(tmp_path, capsys, stub_run):
    stub_run(kept=2, raises=KeyboardInterrupt)
    code, _, err = _status(capsys, _reproduce(tmp_path, "--fresh"))
    assert code == 130
    assert "2 of" in err and "--fresh" not in err.split("resume with:")[1]


def test_ctrl_c_during_verify_is_one_line(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("shieldkit.verification.verify", interrupted)
    shield = _saved_shield(tmp_path / "shield.npz")
    code, _, err = _status(capsys, ["verify", "cliff", "--shield", str(shield), "--out",
                                    str(tmp_path / "report.json")])
    assert code == 130 and _one_line(err) == "shieldkit verify: interrupted"
    assert not (tmp_path / "report.json").exists()


# --------------------------------------------------------------------------- one folder
def test_a_rerun_says_it_resumes_and_how_many_runs_it_reuses(tmp_path, capsys, stub_run):
    calls = stub_run(kept=2)
    assert _status(capsys, _reproduce(tmp_path))[0] == 0
    # the configuration was recorded before the run started
    assert calls[0]["config"]["seeds"] == 1 and calls[0]["env"] == "cliff"
    assert calls[0]["complete"] is False
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 0
    assert err == f"resuming: 2 of {RUNS_1} runs reused from {tmp_path}\n"
    record = json.loads((tmp_path / "run.json").read_text())
    assert record["complete"] is True
    assert sorted(record["files"]) == ["cliff_reward_unsafe.png", "results.json",
                                       "summary.md"]


def test_another_configuration_into_a_used_folder_is_refused(tmp_path, capsys, stub_run):
    stub_run(tag="old", kept=2)
    assert _status(capsys, _reproduce(tmp_path))[0] == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    calls = stub_run(tag="new")
    code, _, err = _status(capsys, ["reproduce", "cliff", "--seeds", "2", "--episodes", "3",
                                    "--jobs", "1", "--quiet", "--out", str(tmp_path)])
    assert code == 2 and not calls
    line = _one_line(err)
    assert line.startswith(f"shieldkit reproduce: error: --out == '{tmp_path}' holds a run "
                           f"of another configuration (episodes: 2 there, 3 here; seeds: "
                           f"1 there, 2 here)")
    assert "choose a new --out, or add --fresh" in line
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    # nor another reproduction
    code, _, err = _status(capsys, ["reproduce", "cartpole", "--quiet", "--out", str(tmp_path)])
    assert code == 2 and "reproduction: \"cliff\" there, \"cartpole\" here" in err


def test_fresh_discards_the_old_run_so_nothing_of_it_is_left(tmp_path, capsys, stub_run):
    stub_run(tag="old", kept=3)
    assert _status(capsys, _reproduce(tmp_path))[0] == 0
    (tmp_path / "cliff_ca_learning_curve.png").write_text("old")  # a figure of the old run
    (tmp_path / "notes.txt").write_text("mine")
    calls = stub_run(tag="new", kept=1)
    code, _, err = _status(capsys, ["reproduce", "cliff", "--seeds", "2", "--jobs", "1",
                                    "--quiet", "--fresh", "--out", str(tmp_path)])
    assert code == 0 and err == "" and len(calls) == 1
    assert len(list(tmp_path.glob("checkpoints/*.json"))) == 1  # the old 3 are gone
    assert not (tmp_path / "cliff_ca_learning_curve.png").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine"  # not shieldkit's: left alone
    for name in ("summary.md", "cliff_reward_unsafe.png"):
        assert (tmp_path / name).read_text() == "new"
    assert json.loads((tmp_path / "run.json").read_text())["config"]["seeds"] == 2


def test_an_interrupted_write_leaves_no_file_of_an_earlier_write(tmp_path, capsys,
                                                                  stub_run):
    stub_run(tag="first", kept=2)
    assert _status(capsys, _reproduce(tmp_path))[0] == 0
    stub_run(tag="second", kept=0, fail_after_results=True)
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 130 and "2 of" in _one_line(err.split("\n", 1)[1])
    # results.json is the new one; the summary and figure of the first write are gone,
    # not left beside it
    assert json.loads((tmp_path / "results.json").read_text()) == {"tag": "second"}
    assert not (tmp_path / "summary.md").exists()
    assert not (tmp_path / "cliff_reward_unsafe.png").exists()
    assert json.loads((tmp_path / "run.json").read_text())["complete"] is False


def test_a_folder_of_output_without_run_json_is_refused(tmp_path, capsys, no_work):
    (tmp_path / "results.json").write_text(json.dumps({"env": "cliff", "config": {}}))
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 2
    assert "holds results.json or checkpoints/ but no run.json" in _one_line(err)


@pytest.mark.parametrize("content, message", [
    ("{not json", "its run.json is not readable"),
    ('{"format": "other"}', "its run.json was not written by shieldkit"),
    ('{"format": "shieldkit-run", "format_version": 9}', "run.json has format_version == 9"),
])
def test_a_broken_or_newer_run_json_is_one_line(tmp_path, capsys, no_work, content,
                                                 message):
    (tmp_path / "run.json").write_text(content)
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 2 and message in _one_line(err)


# --------------------------------------------------------------------------- arguments
@pytest.mark.parametrize("value", ["-1", str(2**63)])
def test_a_bad_root_seed_is_a_usage_error_before_any_folder(tmp_path, capsys, no_work,
                                                             value):
    out = tmp_path / "run"
    code, _, err = _status(capsys, ["reproduce", "cliff", "--root-seed", value, "--out",
                                    str(out)])
    assert code == 2
    assert f"argument --root-seed: '{value}' is not an int >= 0 and < 2**63" in _one_line(err)
    assert not out.exists()  # no checkpoints/ left behind


def test_verify_rejects_a_negative_seed(capsys, no_work):
    code, _, err = _status(capsys, ["verify", "cliff", "--seed", "-1"])
    assert code == 2 and "argument --seed: '-1' is not an int >= 0" in _one_line(err)


def _saved_shield(path: Path) -> Path:
    shield = Shield(OraclePredictor(CliffWalkingModel(12, 4)), threshold=0.7,
                    features=GridFeatures(12, 4, "index"))
    return shield.save(path)


def _truncated(path: Path) -> None:
    data = _saved_shield(path).read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _corrupted(path: Path) -> None:
    data = bytearray(_saved_shield(path).read_bytes())
    for i in range(40, 80):  # inside the first member's data: its CRC no longer matches
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _future_version(path: Path) -> None:
    with np.load(_saved_shield(path), allow_pickle=False) as archive:
        members = {name: archive[name] for name in archive.files}
    header = json.loads(members["__header__"].tobytes().decode())
    header["format_version"] += 1
    members["__header__"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(path, **members)


def _not_a_shield(path: Path) -> None:
    np.savez(path, weights=np.zeros(3))


def _a_predictor(path: Path) -> None:
    OraclePredictor(CliffWalkingModel(12, 4)).save(path)


@pytest.mark.parametrize("make, message", [
    (_truncated, "is not a readable shieldkit file (truncated or corrupted?)"),
    (_corrupted, "is not a readable shieldkit file (truncated or corrupted?)"),
    (_future_version, "has format_version == 2; this shieldkit reads version 1"),
    (_not_a_shield, "has no shieldkit header"),
    (_a_predictor, "holds a 'predictor', expected a 'shield'"),
], ids=["truncated", "corrupted", "future-version", "not-a-shield", "a-predictor"])
def test_verify_a_shield_file_that_cannot_be_loaded_is_one_line(tmp_path, capsys, no_work,
                                                                make, message):
    path = tmp_path / "shield.npz"
    make(path)
    assert path.is_file()
    code, _, err = _status(capsys, ["verify", "cartpole", "--shield", str(path), "--out",
                                    str(tmp_path / "report.json")])
    assert code == 2
    line = _one_line(err)
    assert line.startswith(f"shieldkit verify: error: argument --shield: '{path}'")
    assert message in line
    assert not (tmp_path / "report.json").exists()


def test_verify_a_shield_of_another_environment_is_one_line(tmp_path, capsys, no_work):
    path = _saved_shield(tmp_path / "cliff.npz")
    code, _, err = _status(capsys, ["verify", "cartpole", "--shield", str(path)])
    assert code == 2
    assert "does not fit cartpole: the shield scores 4 actions, the environment has 2" in (
        _one_line(err))


@pytest.mark.parametrize("argv", [["verify", "cartpole"], ["reproduce", "cliff"]],
                         ids=["verify", "reproduce"])
def test_an_out_under_a_file_fails_before_any_work(tmp_path, capsys, no_work, argv):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    code, _, err = _status(capsys, [*argv, "--out", str(blocker / "sub" / "report.json")])
    assert code == 2
    assert (f"--out == '{blocker / 'sub' / 'report.json'}' lies under '{blocker}', which "
            f"is a file, not a folder") in _one_line(err)
    assert blocker.read_text() == "keep me"


@pytest.mark.parametrize("argv", [["verify", "cartpole"], ["reproduce", "cliff"]],
                         ids=["verify", "reproduce"])
def test_an_unwritable_out_fails_before_any_work(tmp_path, capsys, no_work, monkeypatch,
                                                 argv):
    """A folder that refuses files (simulated: the tests run as root, who may write
    anywhere; the real case is the next test)."""
    folder = tmp_path / "readonly"
    folder.mkdir()
    real = tempfile.TemporaryFile

    def refuse(*args, **kwargs):
        if Path(kwargs.get("dir", "")).resolve().is_relative_to(folder.resolve()):
            raise PermissionError(13, "Permission denied")
        return real(*args, **kwargs)

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    out = folder / ("report.json" if argv[0] == "verify" else "run")
    code, _, err = _status(capsys, [*argv, "--out", str(out)])
    assert code == 2
    assert f"--out == '{out}' cannot be written to: Permission denied" in _one_line(err)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into a folder without write permission, so chmod "
                           "cannot make one unwritable (the previous test simulates it)")
def test_an_out_without_write_permission_fails_before_any_work(tmp_path, capsys, no_work):
    folder = tmp_path / "readonly"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        code, _, err = _status(capsys, ["verify", "cartpole", "--out",
                                        str(folder / "report.json")])
    finally:
        folder.chmod(0o700)
    assert code == 2 and "cannot be written to: Permission denied" in _one_line(err)


# --------------------------------------------------------------------------- statuses
def test_a_library_error_during_the_run_is_one_line_status_2(tmp_path, capsys, stub_run):
    stub_run(raises=InvalidInputError("the tabular learner met more than 10 views"))
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 2
    assert _one_line(err) == ("shieldkit reproduce: error: the tabular learner met more "
                              "than 10 views")


def test_shieldkit_traceback_shows_the_traceback_of_a_bad_input_error(tmp_path, capsys,
                                                                      stub_run,
                                                                      monkeypatch):
    stub_run(raises=InvalidInputError("bad"))
    monkeypatch.setenv("SHIELDKIT_TRACEBACK", "1")
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 2 and "Traceback" in err
    assert err.strip().splitlines()[-1] == "shieldkit reproduce: error: bad"


def test_a_bug_keeps_its_traceback_and_has_a_status_of_its_own(tmp_path, capsys, stub_run):
    stub_run(raises=ZeroDivisionError("a bug"))
    code, _, err = _status(capsys, _reproduce(tmp_path))
    assert code == 3  # not 1, which says "false permits found"
    assert "Traceback" in err and "ZeroDivisionError: a bug" in err
    assert err.strip().splitlines()[-1].startswith("shieldkit reproduce: internal error")


@pytest.mark.parametrize("argv", [["--help"], ["reproduce", "--help"], ["verify", "--help"]])
def test_help_lists_the_exit_statuses(capsys, argv):
    code, printed, _ = _status(capsys, argv)
    assert code == 0
    epilog = printed.split("exit status:")[1]
    for status, meaning in (("0", "success"), ("1", "false permits found"),
                            ("2", "bad input"), ("3", "unexpected error"),
                            ("130", "interrupted")):
        assert re.search(rf"^  {status} +.*{meaning}", epilog, re.MULTILINE), (status, epilog)
