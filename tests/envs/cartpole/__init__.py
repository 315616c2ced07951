"""Tests of the pymunk cart-pole, one module per module of ``shieldkit.envs.cartpole``
(a package, so that names such as ``test_env`` stay unique across the suite)."""
