"""Tests of the private raw-Chipmunk module: its guarded import and its self-check."""

from __future__ import annotations

import sys

import pymunk
import pytest

from shieldkit.envs.cartpole import _chipmunk
from shieldkit.envs.cartpole.engine import _Engine


@pytest.fixture
def loaded(monkeypatch):
    """The private module loaded (skips where it is not); its globals restored after."""
    monkeypatch.setattr(_chipmunk, "ffi", _chipmunk.ffi)
    monkeypatch.setattr(_chipmunk, "lib", _chipmunk.lib)
    reason = _chipmunk.load()
    if reason is not None:  # pragma: no cover - another pymunk: the public path runs
        pytest.skip(reason)


def test_load_accepts_the_installed_pymunk(loaded):
    assert pymunk.version.split(".")[0] == str(_chipmunk.SUPPORTED_MAJOR)
    assert _chipmunk.ffi is not None and _chipmunk.lib is not None


@pytest.mark.parametrize(
    ("version", "match"),
    [("6.6.0", "pymunk 6.6.0 is outside the verified range 7.x"),
     ("8.0.0", "pymunk 8.0.0 is outside"),
     ("dev", "'dev' is not a version number")],
)
def test_load_refuses_other_versions(monkeypatch, version, match):
    monkeypatch.setattr(_chipmunk, "ffi", None)
    monkeypatch.setattr(_chipmunk, "lib", None)
    monkeypatch.setattr(pymunk, "version", version)
    assert match in _chipmunk.load()
    assert _chipmunk.ffi is None and _chipmunk.lib is None


def test_load_reports_a_failed_import(monkeypatch):
    monkeypatch.setattr(_chipmunk, "ffi", None)
    monkeypatch.setattr(_chipmunk, "lib", None)
    monkeypatch.setitem(sys.modules, "pymunk._chipmunk_cffi", None)
    assert "pymunk._chipmunk_cffi could not be imported" in _chipmunk.load()
    assert _chipmunk.lib is None


def test_layout_self_check_passes(loaded):
    assert _chipmunk.check_raw_layout(_Engine)


@pytest.mark.parametrize(
    ("name", "shift"), [("_BODY_STATE", 1), ("_PIVOT_JACC", 2), ("_LIMIT_JACC", -1),
                        ("_GROOVE_JACC", 1), ("_CONSTRAINT_WORDS", 1)]
)
def test_layout_self_check_catches_a_moved_field(loaded, monkeypatch, name, shift):
    """A struct field one word off (as a Munk2D ABI change would move it) fails the check."""
    monkeypatch.setattr(_chipmunk, name, getattr(_chipmunk, name) + shift)
    if name == "_BODY_STATE":
        monkeypatch.setattr(_chipmunk, "_BODY_WORDS", _chipmunk._BODY_WORDS + shift)
    assert not _chipmunk.check_raw_layout(_Engine)
