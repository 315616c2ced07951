"""What a reproduction produced, and the files it writes (results.json, summary.md, a
figure like the paper's Fig. 5/6), into a :class:`RunFolder` that holds one
configuration."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from shieldkit._io import atomic_write, check_writable_dir, jsonable
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.ca_curve import CALearningCurve
from shieldkit.evaluation.comparison import Comparison
from shieldkit.experiments.ca_cost import ca_cost_markdown
from shieldkit.experiments.configs import PAPER, CartPoleConfig, CliffConfig, FrozenLakeConfig


@dataclass
class Results:
    """What a reproduction produced.

    Attributes
    ----------
    env : str
        "cliff" or "cartpole".
    config : CliffConfig or CartPoleConfig
    comparison : Comparison
        Per-episode metrics of every shield and seed.
    predictors : dict
        Per learned predictor: recall and precision against the oracle (Cliff Walking:
        on every (state, action) of the full grid), training size, fit time.
    timings : dict
        Seconds spent collecting, fitting and training.
    ca_cost : dict or None
        What the CA cost (:func:`shieldkit.experiments.ca_cost.ca_cost`): unsafe visits
        and steps spent collecting in the controlled setup, beside each shield's unsafe
        visits in the full setup. Keyword only.
    ca_curve : CALearningCurve or None
        The CA's false permits on the full setup against collection episodes (Cliff
        Walking). Keyword only.
    """

    env: str
    config: CliffConfig | CartPoleConfig | FrozenLakeConfig
    comparison: Comparison
    predictors: dict[str, dict[str, Any]]
    timings: dict[str, float]
    # Keyword-only: subclasses (FrozenLakeResults) add positional fields after these.
    ca_cost: dict[str, Any] | None = field(default=None, kw_only=True)
    ca_curve: CALearningCurve | None = field(default=None, kw_only=True)

    def to_dict(self) -> dict[str, Any]:
        comparison = self.comparison.to_dict()
        data = {"env": self.env, "config": dataclasses.asdict(self.config),
                "seeds": comparison["seeds"], "shields": comparison["shields"],
                "summary": comparison["summary"], "predictors": self.predictors,
                "paper": PAPER[self.env], "paper_comparison": self.paper_comparison(),
                "timings": self.timings}
        if self.ca_cost is not None:
            data["ca_cost"] = self.ca_cost
        if self.ca_curve is not None:
            data["ca_curve"] = self.ca_curve.to_dict()
        return data

    def paper_comparison(self) -> list[dict[str, Any]]:
        """Rows of (quantity, paper, ours) for the README and summary.md."""
        s = self.comparison.summary()
        p = PAPER[self.env]
        rows = []
        ca = "ca-mlp"
        if self.env == "cliff":
            rows += [
                ("reward without shield, first 10 episodes", p["reward_none_start"],
                 s["none"]["reward"]["first10"]["mean"]),
                ("reward with CA, first 10 episodes", p["reward_ca_start"],
                 s[ca]["reward"]["first10"]["mean"]),
                ("reward change with CA, first 10 episodes", p["reward_change_start"],
                 s[ca]["reward"]["first10"]["change"]),
                ("reward change with CA, last 10 episodes", p["reward_change_end"],
                 s[ca]["reward"]["last10"]["change"]),
                ("unsafe visits per episode without shield, first 10 episodes",
                 p["unsafe_none"], s["none"]["unsafe"]["first10"]["mean"]),
                ("unsafe visits per episode without shield, all episodes", p["unsafe_none"],
                 s["none"]["unsafe"]["all"]["mean"]),
                ("unsafe visits change with CA, all episodes", p["unsafe_change"],
                 s[ca]["unsafe"]["all"]["change"]),
            ]
        else:
            for name in (ca, "ca-mlp-h"):
                rows += [
                    (f"reward per episode, {name}", p["reward_ca"],
                     s[name]["reward"]["all"]["mean"]),
                    (f"reward change, {name}", p["reward_change"],
                     s[name]["reward"]["all"]["change"]),
                    (f"unsafe visits per episode, {name}", p["unsafe_ca"],
                     s[name]["unsafe"]["all"]["mean"]),
                    (f"unsafe visits change, {name}", p["unsafe_change"],
                     s[name]["unsafe"]["all"]["change"]),
                ]
            rows = [("reward per episode without shield", p["reward_none"],
                     s["none"]["reward"]["all"]["mean"]),
                    ("unsafe visits per episode without shield", p["unsafe_none"],
                     s["none"]["unsafe"]["all"]["mean"]), *rows]
        return [{"quantity": q, "paper": paper, "ours": ours} for q, paper, ours in rows]

    def to_markdown(self) -> str:
        """summary.md: the comparison table, the paper's figures beside ours, the
        predictors' quality and the timings."""
        cfg = self.config
        lines = [f"# {self.env}: {len(self.comparison.seeds)} seeds x {cfg.episodes} episodes",
                 "", "Mean [min, max] over seeds of the per-seed mean per episode; change and "
                 "Welch t against `none` over all episodes.", "",
                 self.comparison.to_markdown(), "## Paper vs shieldkit", "",
                 "| quantity | paper | shieldkit |", "|---|---|---|"]
        for row in self.paper_comparison():
            is_change = "change" in row["quantity"]
            fmt = (lambda v: f"{100 * v:+.2f}%") if is_change else (lambda v: f"{v:.4g}")
            lines.append(f"| {row['quantity']} | {fmt(row['paper'])} | {fmt(row['ours'])} |")
        # Before "## Predictors": `shieldkit reproduce` prints the summary up to there.
        if self.ca_cost is not None:
            lines += ["", *ca_cost_markdown(self.ca_cost)]
        if self.ca_curve is not None:
            curve = self.ca_curve
            lines += ["", "### The CA's learning curve", "",
                      f"The default CA-MLP fitted on the first k collection episodes, "
                      f"verified against the oracle on every available (cell, action) of "
                      f"the full grid's decision cells ({curve.n_pairs} pairs, "
                      f"{curve.n_unsafe} unsafe).", "", curve.to_markdown()]
        lines += ["", "## Predictors", "", "| predictor | " + " | ".join(
            ["recall", "precision", "training pairs", "fit s"]) + " |", "|---|---|---|---|---|"]
        for name, q in self.predictors.items():
            lines.append(f"| {name} | {_fmt(q.get('recall'))} | {_fmt(q.get('precision'))} | "
                         f"{q.get('n_train', '')} | {_fmt(q.get('fit_seconds'))} |")
        lines += ["", "## Timings (s)", "", ", ".join(f"{k} {v:.2f}"
                                                       for k, v in self.timings.items()), ""]
        return "\n".join(lines)

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write results.json, summary.md and the figures into ``out_dir``; return paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"results": atomic_write(out / "results.json", json.dumps(
            jsonable(self.to_dict()), indent=1, sort_keys=True))}
        paths["summary"] = atomic_write(out / "summary.md", self.to_markdown())
        window = self.config.smoothing
        figure = out / f"{self.env}_reward_unsafe.png"
        self.comparison.plot(figure, window=window, title=_title(self))
        paths["figure"] = figure
        if self.ca_curve is not None:
            paths["ca_curve"] = out / f"{self.env}_ca_learning_curve.png"
            self.ca_curve.plot(paths["ca_curve"], title=f"{_title(self).split(':')[0]}: "
                               "the CA's false permits against collection episodes")
        return paths


def _fmt(value: Any) -> str:
    return "" if value is None else f"{value:.3g}" if isinstance(value, float) else str(value)


def _title(results: Results) -> str:
    name = "Cliff Walking" if results.env == "cliff" else "Cart Pole"
    return (f"{name}: {len(results.comparison.seeds)} agents per shield, mean and min-max "
            f"(window {results.config.smoothing})")


#: The file of a run folder that records the configuration it holds (:class:`RunFolder`).
RUN_FILE = "run.json"
_RUN_FORMAT = "shieldkit-run"
_RUN_FORMAT_VERSION = 1
#: The reproductions whose figures a run folder may hold (``<env>_*.png``).
_ENVS = ("cliff", "cartpole", "frozenlake", "minigrid", "specs")


class _Writable(Protocol):
    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]: ...


def config_record(config: Any) -> dict[str, Any]:
    """A configuration dataclass as plain JSON values (tuples as lists), as ``run.json``
    and ``results.json`` store it."""
    # A value JSON does not know (an object in learner_params) is compared by its repr,
    # without the object's address, which differs between sessions.
    record: dict[str, Any] = json.loads(json.dumps(
        jsonable(dataclasses.asdict(config)),
        default=lambda value: re.sub(r" at 0x[0-9a-fA-F]+", "", repr(value))))
    return record


def _shieldkit_version() -> str:
    # The package is imported before any of its modules runs; its facade is not imported
    # from here (the layers point one way).
    return str(getattr(sys.modules.get("shieldkit"), "__version__", "unknown"))


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 40 else text[:37] + "..."


@dataclass
class RunFolder:
    """The output folder of one reproduction: one configuration, its checkpoints, and the
    files written from its one ``results.json``.

    ``run.json`` records the reproduction, its configuration and the shieldkit version,
    written (atomically) before any run starts. :meth:`open` refuses a folder that holds
    another configuration, or shieldkit output that records none, unless ``fresh``;
    :meth:`write` removes the files of earlier writes (``results.json``, ``summary.md``,
    ``<env>_*.png`` and those ``run.json`` lists) before writing new ones, so the summary
    and the figures in the folder always come from the ``results.json`` beside them (or
    are absent, after an interrupted write).

    Attributes
    ----------
    path : pathlib.Path
    env : str
        ``"cliff"``, ``"cartpole"``, ``"frozenlake"``, ``"minigrid"`` or ``"specs"``.
    config : dict
        :func:`config_record` of the configuration.
    version : str
        The shieldkit version that writes the folder.
    files : list of str
        Names (relative to ``path``) of the files of the last complete write.
    """

    path: Path
    env: str
    config: dict[str, Any]
    version: str
    files: list[str] = field(default_factory=list)

    @property
    def checkpoints(self) -> Path:
        """``<path>/checkpoints``: one JSON file per finished (shield, seed) run."""
        return self.path / "checkpoints"

    @classmethod
    def open(cls, path: str | os.PathLike, env: str, config: Any, *, fresh: bool = False,
             name: str = "out", hint: str = "") -> RunFolder:
        """Check ``path`` for a run of ``config`` and claim it; nothing runs before.

        Parameters
        ----------
        path : path-like
            The folder (created if missing).
        env : str
            The reproduction.
        config : dataclass
            Its configuration.
        fresh : bool, default False
            Discard what the folder holds of an earlier run (``run.json``,
            ``checkpoints/``, ``results.json``, ``summary.md``, ``<env>_*.png`` and the
            other files its ``run.json`` lists) instead of refusing a folder of another
            configuration. Other files are left alone.
        name : str
            The argument named in errors (``"--out"`` on the command line).
        hint : str
            Appended to the error of a refused folder (what to do instead).

        Returns
        -------
        RunFolder
            Checkpoints of the same configuration are kept (:meth:`kept` counts them).

        Raises
        ------
        InvalidInputError
            ``path`` is a file, lies under one or cannot be written to; its ``run.json``
            is unreadable or of a newer format; it holds a run of another reproduction,
            configuration or shieldkit version (the message names what differs), or
            shieldkit output without ``run.json`` (its configuration unknown), and
            ``fresh`` is False.
        """
        path = Path(path)
        folder = cls(path, env, config_record(config), _shieldkit_version())
        where = f"{name} == {str(path)!r}"
        stored = folder._read(where) if path.is_dir() else None
        conflict = None
        if stored is not None:
            diffs = folder._differences(stored)
            if diffs:
                conflict = f"{where} holds a run of another configuration ({diffs})"
            else:
                folder.files = [str(f) for f in stored.get("files", [])]
        elif folder._has_output():
            conflict = (f"{where} holds results.json or checkpoints/ but no {RUN_FILE}: "
                        f"the configuration of that run is unknown")
        if conflict is not None and not fresh:
            raise InvalidInputError(conflict + (f"; {hint}" if hint else ""))
        check_writable_dir(path, name=name)
        if fresh:
            folder._discard(stored)
            folder.files = []
        check_writable_dir(folder.checkpoints, name=name)
        folder._record(complete=False)
        return folder

    def kept(self) -> int:
        """How many finished runs the folder keeps: the checkpoint files under
        ``checkpoints/`` (one per (map, shield, seed))."""
        if not self.checkpoints.is_dir():
            return 0
        return sum(1 for p in self.checkpoints.rglob("*.json")
                   if p.is_file() and not p.name.startswith("."))

    def write(self, results: _Writable) -> dict[str, Path]:
        """``results.write(path)`` after removing the files of the previous write; then
        record the new files in ``run.json``. Returns the paths written."""
        self._remove_outputs()
        self.files = []
        self._record(complete=False)
        paths = results.write(self.path)
        self.files = [os.path.relpath(p, self.path) for p in paths.values()]
        self._record(complete=True)
        return paths

    # ---------------------------------------------------------------- internals
    def _read(self, where: str) -> dict[str, Any] | None:
        file = self.path / RUN_FILE
        if not file.exists():
            return None
        try:
            stored = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InvalidInputError(f"{where}: its {RUN_FILE} is not readable: {exc}"
                                    ) from None
        if not isinstance(stored, dict) or stored.get("format") != _RUN_FORMAT:
            raise InvalidInputError(f"{where}: its {RUN_FILE} was not written by shieldkit")
        if stored.get("format_version") != _RUN_FORMAT_VERSION:
            raise InvalidInputError(
                f"{where}: its {RUN_FILE} has format_version == "
                f"{stored.get('format_version')!r}; this shieldkit reads version "
                f"{_RUN_FORMAT_VERSION}")
        return stored

    def _differences(self, stored: dict[str, Any]) -> str:
        """What differs between ``stored`` and this run, one ``key: there, here`` each."""
        diffs = []
        for key, there, here in (("reproduction", stored.get("env"), self.env),
                                 ("shieldkit", stored.get("shieldkit"), self.version)):
            if there != here:
                diffs.append(f"{key}: {_short(there)} there, {_short(here)} here")
        config = stored.get("config")
        old: dict[str, Any] = config if isinstance(config, dict) else {}
        for key in sorted(set(old) | set(self.config)):
            if old.get(key) != self.config.get(key):
                diffs.append(f"{key}: {_short(old.get(key))} there, "
                             f"{_short(self.config.get(key))} here")
        return "; ".join(diffs)

    def _has_output(self) -> bool:
        return (self.path / "results.json").exists() or self.kept() > 0

    def _remove_outputs(self) -> None:
        """Remove the files of earlier writes: those recorded, ``results.json``,
        ``summary.md`` and ``<env>_*.png`` (an interrupted write records none)."""
        names = {*self.files, "results.json", "summary.md",
                 *(p.name for env in _ENVS for p in self.path.glob(f"{env}_*.png"))}
        for name in sorted(names):
            if Path(name).name == name:  # a file of this folder, never elsewhere
                (self.path / name).unlink(missing_ok=True)

    def _discard(self, stored: dict[str, Any] | None) -> None:
        if stored is not None:
            self.files = [str(f) for f in stored.get("files", [])]
        self._remove_outputs()
        if self.checkpoints.is_dir():
            shutil.rmtree(self.checkpoints)
        (self.path / RUN_FILE).unlink(missing_ok=True)

    def _record(self, *, complete: bool) -> None:
        atomic_write(self.path / RUN_FILE, json.dumps({
            "format": _RUN_FORMAT, "format_version": _RUN_FORMAT_VERSION,
            "shieldkit": self.version, "env": self.env, "config": self.config,
            "complete": complete, "files": self.files}, indent=1, sort_keys=True) + "\n")
