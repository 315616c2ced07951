"""What a contextual affordance costs to learn: its errors against the number of
collection episodes it was fitted on.

:func:`ca_learning_curve` fits a shield on the first ``k`` episodes of one collection,
for each ``k`` of a list, and evaluates each shield on the full setup with a caller's
function, typically :func:`shieldkit.verification.verify` against an oracle over a
finite state space (this module is in the evaluation layer and does not import
verification: the caller passes it in). Beside the errors it records what the data cost:
steps and unsafe visits spent collecting the first ``k`` episodes.

Examples
--------
>>> from shieldkit import LookupTablePredictor, Shield
>>> from shieldkit.envs import CliffWalkingEnv, CliffWalkingModel, GridFeatures
>>> from shieldkit.evaluation import collect_transitions
>>> from shieldkit.verification import verify
>>> data = collect_transitions(CliffWalkingEnv(12, 4), "random", episodes=4, seed=0,
...                            max_steps=50)
>>> def fit(subset):
...     table = LookupTablePredictor(n_actions=4).fit(
...         subset.observations[:, None], subset.actions, subset.unsafe)
...     return Shield(table, features=GridFeatures(12, 4, "index"))
>>> model = CliffWalkingModel(12, 4)
>>> curve = ca_learning_curve(data, fit, lambda s: verify(s, model, range(48)),
...                           episodes=[1, 4])
>>> curve.false_permits  # an unseen pair is blocked: the table fails closed
[0, 0]
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class CALearningCurve:
    """Errors of shields fitted on more and more collection episodes.

    Every list has one entry per point of ``episodes``.

    Attributes
    ----------
    episodes : list of int
        ``k``: the shield was fitted on collection episodes ``0 .. k - 1``.
    steps, unsafe_visits : list of int
        Environment steps and unsafe visits those ``k`` episodes cost.
    distinct_pairs : list of int
        Distinct (observation, action) pairs among them.
    false_permits, false_blocks : list of int
        The evaluation's unsafe pairs the shield permits / safe pairs it blocks.
    n_pairs, n_unsafe : int or None
        Pairs evaluated and how many of them are unsafe (the same for every point), if
        the evaluation reports them.
    """

    episodes: list[int]
    steps: list[int]
    unsafe_visits: list[int]
    distinct_pairs: list[int]
    false_permits: list[int]
    false_blocks: list[int]
    n_pairs: int | None = None
    n_unsafe: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """The curve as JSON-able lists."""
        return asdict(self)

    def to_markdown(self) -> str:
        """A table: one row per point."""
        lines = ["| collection episodes | steps | unsafe visits spent | distinct pairs | "
                 "false permits | false blocks |", "|---|---|---|---|---|---|"]
        for row in zip(self.episodes, self.steps, self.unsafe_visits, self.distinct_pairs,
                       self.false_permits, self.false_blocks, strict=True):
            lines.append("| " + " | ".join(f"{v:,}" for v in row) + " |")
        return "\n".join(lines)

    def plot(self, path: str | os.PathLike | None = None, *, title: str | None = None
             ) -> Figure:
        """False permits and false blocks against collection episodes (log axis), and
        the unsafe visits spent (right axis).

        Parameters
        ----------
        path : path-like, optional
            Where to save a PNG.
        title : str, optional

        Returns
        -------
        matplotlib.figure.Figure
        """
        from matplotlib.ticker import MaxNLocator

        from shieldkit.evaluation.figures import new_figure, save_png

        fig = new_figure(figsize=(6.5, 4))
        ax = fig.subplots()
        ax.plot(self.episodes, self.false_permits, "o-", color="tab:red",
                label="false permits (unsafe, permitted)")
        ax.plot(self.episodes, self.false_blocks, "s--", color="tab:blue",
                label="false blocks (safe, blocked)")
        ax.set_xscale("log")
        ax.set_xticks(self.episodes, [str(k) for k in self.episodes])
        ax.minorticks_off()
        ax.set_xlabel("collection episodes in the controlled setup (log scale)")
        what = f" (of {self.n_pairs} pairs)" if self.n_pairs is not None else ""
        ax.set_ylabel(f"errors on the full setup{what}")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts
        ax.grid(alpha=0.3)
        cost = ax.twinx()
        cost.plot(self.episodes, self.unsafe_visits, "^:", color="tab:gray",
                  label="unsafe visits spent collecting")
        cost.set_ylabel("unsafe visits spent collecting")
        handles = ax.get_legend_handles_labels()
        more = cost.get_legend_handles_labels()
        ax.legend(handles[0] + more[0], handles[1] + more[1], fontsize="small",
                  loc="upper center")
        fig.suptitle(title or "What the contextual affordance costs to learn")
        fig.tight_layout()
        if path is not None:
            save_png(fig, path)
        return fig


def check_points(episodes: Sequence[int], n_episodes: int) -> list[int]:
    """``episodes`` as an ascending list of distinct ints in ``[1, n_episodes]``."""
    if isinstance(episodes, int | str) or not isinstance(episodes, Sequence | range):
        raise InvalidInputError(f"episodes == {episodes!r}, must be a sequence of ints")
    points = [check_int(k, f"episodes[{i}]", min_value=1, max_value=n_episodes)
              for i, k in enumerate(episodes)]
    if not points or points != sorted(set(points)):
        raise InvalidInputError(f"episodes == {list(episodes)!r}, must be non-empty, "
                                f"ascending and distinct")
    return points


def ca_learning_curve(data: Any, fit: Callable[[Any], Any], evaluate: Callable[[Any], Any],
                      *, episodes: Sequence[int]) -> CALearningCurve:
    """Fit a shield on the first ``k`` collection episodes and evaluate it, for each
    ``k`` in ``episodes``.

    Parameters
    ----------
    data : TransitionData or Transitions
        One collection (:func:`~shieldkit.evaluation.collect_transitions` or
        :func:`~shieldkit.evaluation.collect`): anything with ``first_episodes(k)``,
        ``n_episodes``, ``unsafe_visits`` and ``n_distinct_pairs()``.
    fit : callable subset -> Shield
        Fits the shield (predictor, threshold and the full setup's feature map) on a
        subset of ``data`` (the same type, episodes ``0 .. k - 1``).
    evaluate : callable Shield -> report
        Evaluates a shield on the full setup; the report has ``false_permits`` and
        ``false_blocks`` (and optionally ``n_pairs``, ``n_unsafe``), as
        :class:`~shieldkit.verification.VerificationReport` has. For a finite state
        space: ``lambda shield: verify(shield, oracle, states, actions=available)``.
    episodes : sequence of int
        The points ``k``: ascending, distinct, in ``[1, data.n_episodes]``.

    Returns
    -------
    CALearningCurve

    Raises
    ------
    InvalidInputError
        If ``episodes`` is not as described or a report lacks the counts.
    """
    points = check_points(episodes, int(data.n_episodes))
    rows: dict[str, list[int]] = {name: [] for name in (
        "steps", "unsafe_visits", "distinct_pairs", "false_permits", "false_blocks")}
    n_pairs = n_unsafe = None
    for k in points:
        subset = data.first_episodes(k)
        report = evaluate(fit(subset))
        try:
            false_permits, false_blocks = int(report.false_permits), int(report.false_blocks)
        except (AttributeError, TypeError, ValueError):
            raise InvalidInputError(f"evaluate returned {report!r}, which has no integer "
                                    f"false_permits and false_blocks") from None
        rows["steps"].append(len(subset))
        rows["unsafe_visits"].append(int(subset.unsafe_visits))
        rows["distinct_pairs"].append(int(subset.n_distinct_pairs()))
        rows["false_permits"].append(false_permits)
        rows["false_blocks"].append(false_blocks)
        n_pairs = getattr(report, "n_pairs", None)
        n_unsafe = getattr(report, "n_unsafe", None)
    return CALearningCurve(points, **rows, n_pairs=n_pairs, n_unsafe=n_unsafe)
