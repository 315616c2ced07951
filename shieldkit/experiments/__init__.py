"""The paper's experiments (and other reproductions): configurations, pipelines and the
files they write. ``shieldkit.experiments.reproduce.run(config)`` runs one."""
