"""CI's lock (.ci/constraints.txt) pins every package the project asks for, within the
bounds pyproject.toml declares, and the package itself pins nothing exactly (torch
included: a user's environment decides, CI's lock pins it)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _lock() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / ".ci" / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            pins[_normal(name)] = Version(version)
    return pins


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirements() -> list[Requirement]:
    requirements = [Requirement(r) for r in PROJECT["dependencies"]]
    for extra in PROJECT["optional-dependencies"].values():
        requirements += [Requirement(r) for r in extra if not r.startswith("shieldkit")]
    return requirements


@pytest.mark.parametrize("requirement", _requirements(), ids=str)
def test_the_lock_pins_every_requirement_within_its_bounds(requirement):
    pins = _lock()
    name = _normal(requirement.name)
    assert name in pins, f"{requirement.name} is not in .ci/constraints.txt"
    assert requirement.specifier.contains(pins[name], prereleases=True), (
        f".ci/constraints.txt pins {requirement.name}=={pins[name]}, outside "
        f"pyproject.toml's {requirement}")


def test_dependencies_are_ranges_not_exact_pins():
    exact = [r for r in PROJECT["dependencies"] if "==" in r]
    assert not exact, f"pin these in .ci/constraints.txt, not in the package: {exact}"
    assert _lock()["torch"] == Version("2.13.0")  # the CPU wheel these machines carry


def test_ci_installs_from_the_lock():
    run = (ROOT / ".ci" / "run").read_text()
    wheel = (ROOT / ".ci" / "wheel").read_text()
    assert "-c .ci/constraints.txt" in run
    assert '-c "$root/.ci/constraints.txt"' in wheel
