"""Gating micro-benchmarks (a package, so its conftest does not shadow the
``conftest`` module other suites import by name)."""
