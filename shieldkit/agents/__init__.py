"""Tabular agents: SARSA (the paper's) and Q-learning."""

from shieldkit.agents.tabular import AgentConfig, TabularAgent

__all__ = ["AgentConfig", "TabularAgent"]
