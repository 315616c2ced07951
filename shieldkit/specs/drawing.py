"""Printing and drawing an automaton: guards as short Boolean formulas, DOT, a figure.

The letters that lead from one state to another are shown as one guard, a sum of prime
implicants (Quine-McCluskey with a greedy cover: short, though not always the shortest):
``{p}, {p, q}`` over ``(p, q)`` is ``p``. Bad states are drawn double-circled and red,
the initial state has an incoming arrow. :func:`draw` uses a matplotlib ``Figure`` on the
Agg canvas (never ``matplotlib.use``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from shieldkit.specs.automaton import Automaton

#: Beyond this many propositions a guard is shown as its number of letters.
MAX_GUARD_PROPOSITIONS = 8


def _merge(a: tuple[int, int], b: tuple[int, int]) -> tuple[int, int] | None:
    """Two cubes (value bits, care mask) differing in one cared bit, merged."""
    (va, ma), (vb, mb) = a, b
    if ma != mb:
        return None
    diff = (va ^ vb) & ma
    if diff and not diff & (diff - 1):
        return va & ~diff, ma & ~diff
    return None


def guard(letters: Sequence[int], propositions: tuple[str, ...]) -> str:
    """A Boolean formula true exactly on ``letters`` (bitmasks over ``propositions``)."""
    m = len(propositions)
    chosen = sorted(set(int(x) for x in letters))
    if len(chosen) == 2 ** m:
        return "true"
    if not chosen:
        return "false"
    if m > MAX_GUARD_PROPOSITIONS:
        return f"{len(chosen)} valuations"
    full = (1 << m) - 1
    cubes = {(x, full) for x in chosen}
    primes: set[tuple[int, int]] = set()
    while cubes:
        merged: set[tuple[int, int]] = set()
        used: set[tuple[int, int]] = set()
        ordered = sorted(cubes)
        for i, a in enumerate(ordered):
            for b in ordered[i + 1:]:
                c = _merge(a, b)
                if c is not None:
                    merged.add(c)
                    used.update((a, b))
        primes |= cubes - used
        cubes = merged
    remaining, cover = set(chosen), []
    while remaining:  # greedy: the prime covering most of what is left, then the fewest bits
        best = max(sorted(primes), key=lambda c: (
            sum(1 for x in remaining if x & c[1] == c[0]), -bin(c[1]).count("1")))
        cover.append(best)
        remaining = {x for x in remaining if x & best[1] != best[0]}
    terms = []
    for value, mask in cover:
        literals = [("" if value >> i & 1 else "!") + p for i, p in enumerate(propositions)
                    if mask >> i & 1]
        terms.append(" & ".join(literals) if literals else "true")
    if len(terms) == 1:
        return terms[0]
    return " | ".join(f"({t})" if " & " in t else t for t in terms)


def edges(automaton: Automaton) -> list[tuple[int, int, str]]:
    """``(source, target, guard)`` for every pair of states with a transition."""
    out = []
    for q in range(automaton.n_states):
        row = automaton.table[q]
        for target in np.unique(row).tolist():
            letters = np.flatnonzero(row == target).tolist()
            out.append((q, int(target), guard(letters, automaton.propositions)))
    return out


def _name(automaton: Automaton, q: int) -> str:
    return automaton.names[q] if automaton.names is not None else str(q)


def to_dot(automaton: Automaton) -> str:
    """The automaton in Graphviz's DOT language."""
    lines = ["digraph automaton {", "  rankdir=LR;", '  init [shape=point, label=""];']
    for q in range(automaton.n_states):
        style = ("doublecircle, color=red, fontcolor=red" if automaton.bad[q]
                 else "circle")
        label = _name(automaton, q).replace('"', "'")
        lines.append(f'  q{q} [shape={style}, label="{label}"];')
    lines.append(f"  init -> q{automaton.initial};")
    for source, target, text in edges(automaton):
        lines.append(f'  q{source} -> q{target} [label="{text}"];')
    lines.append("}")
    return "\n".join(lines) + "\n"


def draw(automaton: Automaton, ax: Axes | None = None, *, title: str | None = None
         ) -> Figure:
    """Draw the automaton (states on a circle, or in a row for up to 2 states).

    Parameters
    ----------
    automaton : Automaton
    ax : matplotlib Axes, optional
        Drawn into; default: a new ``Figure`` on the Agg canvas.
    title : str, optional
        Default: the automaton's formula, if any.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Circle, FancyArrowPatch

    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        n = automaton.n_states
        size = 2 * max(1.4, 0.55 * n) + 2.3  # the drawing's extent, in data units
        figure = Figure(figsize=(max(4.0, 2.5 * n + 1), 2.6) if n <= 2
                        else (0.75 * size, 0.75 * size))
        FigureCanvasAgg(figure)
        ax = figure.add_subplot()
    figure = ax.get_figure()  # type: ignore[assignment]
    n = automaton.n_states
    if n <= 2:
        xy = np.stack([np.arange(n) * 2.5, np.zeros(n)], axis=1)
    else:  # on a circle, clockwise from the left
        angle = np.pi - 2 * np.pi * np.arange(n) / n
        xy = max(1.4, 0.55 * n) * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    radius = 0.45
    for q in range(n):
        color = "tab:red" if automaton.bad[q] else "black"
        ax.add_patch(Circle((float(xy[q, 0]), float(xy[q, 1])), radius, fill=False,
                            color=color, lw=1.5))
        if automaton.bad[q]:
            ax.add_patch(Circle((float(xy[q, 0]), float(xy[q, 1])), radius * 0.82,
                                fill=False, color=color, lw=1.0))
        ax.text(float(xy[q, 0]), float(xy[q, 1]), _name(automaton, q), ha="center",
                va="center", color=color, fontsize=7)
    start = xy[automaton.initial]
    ax.add_patch(FancyArrowPatch(start - (1.0, 0.0), start - (radius, 0.0),
                                 arrowstyle="-|>", mutation_scale=12))
    for source, target, text in edges(automaton):
        a, b = xy[source], xy[target]
        if source == target:
            ax.add_patch(FancyArrowPatch(a + np.array([-0.15, radius]),
                                         a + np.array([0.15, radius]),
                                         connectionstyle="arc3,rad=-2.5",
                                         arrowstyle="-|>", mutation_scale=10))
            ax.text(a[0], a[1] + radius + 0.45, text, ha="center", fontsize=7)
            continue
        direction = (b - a) / np.linalg.norm(b - a)
        ax.add_patch(FancyArrowPatch(a + radius * direction, b - radius * direction,
                                     connectionstyle="arc3,rad=0.25", arrowstyle="-|>",
                                     mutation_scale=10))
        # the middle of matplotlib's arc3 curve: the chord's middle, moved sideways by
        # rad / 2 of the chord (rotated a quarter turn clockwise)
        dx, dy = b - a
        middle = (a + b) / 2 + 0.125 * np.array([dy, -dx])
        ax.text(float(middle[0]), float(middle[1]), text, ha="center", va="center",
                fontsize=7,
                bbox={"boxstyle": "round", "fc": "white", "ec": "none", "alpha": 0.8})
    ax.set_xlim(xy[:, 0].min() - 1.3, xy[:, 0].max() + 1.0)
    ax.set_ylim(xy[:, 1].min() - 1.0, xy[:, 1].max() + 1.2)
    ax.set_aspect("equal")
    ax.axis("off")
    heading = title if title is not None else automaton.formula
    if heading:
        ax.set_title(heading, fontsize=9)
    return figure
