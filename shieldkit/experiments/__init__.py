"""The paper's experiments: collect in the controlled setup, fit, train shielded agents."""
