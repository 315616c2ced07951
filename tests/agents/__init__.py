"""Tests of shieldkit.agents."""
