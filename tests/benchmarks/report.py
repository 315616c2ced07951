"""Gating micro-benchmarks: run the suite and write a markdown report of medians and ratios.

Usage::

    python -m tests.benchmarks.report [--out FILE] [--quick] [--json FILE] [-- PYTEST_ARGS...]

It runs ``pytest tests/benchmarks --benchmark-enable --benchmark-json=...`` in a
subprocess (from the project checkout; the suite is part of the tests, not of the
installed package), then writes one markdown table per benchmark group: the median per
call in µs and its ratio to the group's baseline, measured in the same run. Ratios are
what to compare across machines or runs; absolute times vary with the machine and its
load. ``--quick`` takes a few rounds only (a smoke run, noisy figures).

The definitions shared by the benchmark files (``measure``, the cells and batch sizes,
the group names) are in ``tests/benchmarks/constants.py``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tests.benchmarks.targets import fmt_ratio, fmt_us, per_call, targets

# ------------------------------------------------------------------ runner
FULL_OPTIONS = ["--benchmark-min-rounds=5", "--benchmark-max-time=0.3",
                "--benchmark-warmup=on", "--benchmark-warmup-iterations=200"]
QUICK_OPTIONS = ["--benchmark-min-rounds=3", "--benchmark-max-time=0.01",
                 "--benchmark-warmup=off"]


def _project_root() -> Path:
    """The checkout holding ``tests/benchmarks``: this file's parent's parent, or cwd."""
    for root in (Path(__file__).resolve().parents[1], Path.cwd()):
        if (root / "tests" / "benchmarks").is_dir():
            return root
    raise FileNotFoundError("tests/benchmarks not found: run from the shieldkit checkout")


def run_suite(json_path: Path, *, quick: bool = False,
              extra_args: Sequence[str] = ()) -> tuple[int, list[str]]:
    """Run the benchmark suite with pytest-benchmark enabled; return (exit code, command)."""
    root = _project_root()
    command = [sys.executable, "-m", "pytest", "tests/benchmarks", "-q", "-p",
               "no:cacheprovider", "--benchmark-enable", f"--benchmark-json={json_path}",
               "--benchmark-disable-gc", "--benchmark-sort=fullname",
               *(QUICK_OPTIONS if quick else FULL_OPTIONS), *extra_args]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    return subprocess.call(command, cwd=root, env=env), command


# ------------------------------------------------------------------ report
def _fmt_bytes(n: float) -> str:
    return f"{n / 1e6:.2f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def _groups(benchmarks: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    groups: dict[str, list[dict[str, Any]]] = {}
    for bench in benchmarks:
        groups.setdefault(bench["group"] or "(no group)", []).append(bench)
    for rows in groups.values():
        rows.sort(key=lambda b: not b["extra_info"].get("baseline", False))
    return groups


def _extra_text(bench: dict[str, Any], median: float) -> str:
    info = bench["extra_info"]
    parts = []
    if info.get("rows"):
        parts.append(f"{info['rows'] / median / 1e6:.2f} M rows/s")
    if info.get("steps"):
        parts.append(f"{info['steps']} steps, {fmt_us(bench['stats']['median'])} µs/episode")
    for key in ("blas_threads", "torch_threads"):
        if key in info:
            parts.append(f"{key.replace('_', ' ')}: {info[key]}")
    for key in ("retained_bytes", "saved_bytes", "array_bytes"):
        if key in info:
            parts.append(f"{key.replace('_bytes', '')}: {_fmt_bytes(info[key])}")
    if info.get("note"):
        parts.append(str(info["note"]))
    return "; ".join(parts)


def render_report(data: dict[str, Any], *, command: Sequence[str], quick: bool) -> str:
    """Markdown report of a pytest-benchmark JSON document."""
    benchmarks = data.get("benchmarks", [])
    machine = data.get("machine_info", {})
    when = data.get("datetime") or _dt.datetime.now(_dt.UTC).isoformat()
    lines = [
        "# shieldkit gating benchmarks",
        "",
        f"- Date: {when[:19].replace('T', ' ')} UTC; mode: {'quick (noisy)' if quick else 'full'}",
        f"- Machine: {machine.get('cpu', {}).get('brand_raw', platform.processor() or '?')}, "
        f"{os.cpu_count()} logical CPUs, Python {platform.python_version()}, "
        f"{_versions()}",
        f"- Command: `python -m tests.benchmarks.report{' --quick' if quick else ''}` "
        f"(runs `{' '.join(_short(command))}`)",
        "",
        "How to read: each table is one group of like-for-like measurements. *median* is "
        "the median time per call in microseconds (per environment step for the SARSA "
        "episodes); *ratio* divides it by the group's **baseline** row, measured in the "
        "same run, so ratios survive a noisy machine better than times. `risk_unchecked` "
        "and `predict_proba_unchecked` skip input/output validation (the shield's hot path); "
        "*live* means the shield calls the predictor on every decision "
        "(`precompute=False`), *precomputed* that it answers from a table built once "
        "over the finite observation space. *min* is the fastest round: on a machine "
        "shared with other work, load only ever adds time, so the ratio of minima is the "
        "steadier comparison when the two disagree. Target verdicts use medians.",
        "",
        "## Targets",
        "",
        "| target | measured | verdict |",
        "|---|---|---|",
    ]
    lines += [f"| {t} | {m} | {v} |" for t, m, v in targets(benchmarks)]
    for group, rows in _groups(benchmarks).items():
        baseline = next((b for b in rows if b["extra_info"].get("baseline")), None)
        base = per_call(baseline) if baseline else None
        base_min = per_call(baseline, "min") if baseline else None
        lines += ["", f"## {group}", "",
                  "| benchmark | median µs | ratio | min µs | ratio of min | notes |",
                  "|---|---:|---:|---:|---:|---|"]
        for bench in rows:
            per, low = per_call(bench), per_call(bench, "min")
            name = f"`{bench['name']}`"
            if bench is baseline:
                name += " **baseline**"
            ratio = "1.00x" if bench is baseline else (fmt_ratio(per / base) if base else "")
            ratio_min = ("1.00x" if bench is baseline
                         else fmt_ratio(low / base_min) if base_min else "")
            lines.append(f"| {name} | {fmt_us(per)} | {ratio} | {fmt_us(low)} | {ratio_min} "
                         f"| {_extra_text(bench, per)} |")
    return "\n".join(lines) + "\n"


def _short(command: Sequence[str]) -> list[str]:
    out = ["pytest" if i == 0 else part for i, part in enumerate(command) if i != 1 and i != 2]
    return [p if not p.startswith("--benchmark-json=") else "--benchmark-json=..." for p in out]


def _versions() -> str:
    parts = []
    for module in ("numpy", "torch", "sklearn", "gymnasium"):
        try:
            parts.append(f"{module} {__import__(module).__version__}")
        except ImportError:  # pragma: no cover - all are dependencies
            pass
    try:
        from threadpoolctl import threadpool_info
        blas = [f"{i['internal_api']} {i.get('version')} ({i['num_threads']} threads)"
                for i in threadpool_info() if i["user_api"] == "blas"]
        parts.append("BLAS " + ", ".join(blas))
    except Exception:  # informational only
        pass
    return ", ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m tests.benchmarks.report``."""
    parser = argparse.ArgumentParser(
        prog="python -m tests.benchmarks.report",
        description="Run the gating micro-benchmarks and write a markdown table of medians "
                    "and ratios to each group's baseline.")
    parser.add_argument("--out", type=Path, default=None,
                        help="markdown file to write (default: print to stdout)")
    parser.add_argument("--json", type=Path, default=None,
                        help="also keep pytest-benchmark's raw JSON here")
    parser.add_argument("--quick", action="store_true",
                        help="few rounds per benchmark: a smoke run, noisy figures")
    parser.add_argument("pytest_args", nargs="*",
                        help="extra pytest arguments after '--' (for example -k decide)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        json_path = args.json or Path(tmp) / "bench.json"
        code, command = run_suite(json_path.resolve(), quick=args.quick,
                                  extra_args=args.pytest_args)
        if not json_path.exists():
            print(f"benchmarks: pytest exited with {code} and wrote no results",
                  file=sys.stderr)
            return code or 1
        data = json.loads(json_path.read_text())
    report = render_report(data, command=command, quick=args.quick)
    if args.out is None:
        sys.stdout.write(report)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(report)
        print(f"wrote {args.out}")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
