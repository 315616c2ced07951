"""shieldkit tests."""
