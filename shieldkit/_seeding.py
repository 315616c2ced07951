"""Explicit randomness: one root seed derives every run's seed; nothing seeds globally."""

from __future__ import annotations

import numbers

import numpy as np

from shieldkit.errors import InvalidInputError

#: The spawn key of the data-collection seed, far from the agents' keys 0, 1, 2, ...
_COLLECTION_KEY = 2**32 - 1


def check_seed(seed: object, name: str = "root_seed") -> int:
    """``seed`` as an int >= 0, the seeds numpy's ``SeedSequence`` accepts.

    Raises
    ------
    InvalidInputError
        If ``seed`` is not an int (a bool is not) or is negative; the message names
        ``name``.
    """
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InvalidInputError(f"{name} == {seed!r}, must be an int >= 0")
    return int(seed)


def check_random_state(seed: object) -> np.random.Generator:
    """Turn None, an int >= 0 or a Generator into a ``numpy.random.Generator``.

    A Generator is returned as it is (shared, not copied), as scikit-learn's
    ``check_random_state`` does for a ``RandomState``.
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None:
        return np.random.default_rng(None)
    if isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
        return np.random.default_rng(check_seed(seed, "seed"))
    raise InvalidInputError(f"seed == {seed!r}, must be None, an int >= 0 or a numpy "
                            f"Generator")


def derive_seeds(root_seed: int, n: int) -> list[int]:
    """``n`` independent 32-bit seeds from one root seed (numpy ``SeedSequence.spawn``).

    The i-th seed does not depend on ``n``: more seeds extend the list.

    Raises
    ------
    InvalidInputError
        If ``root_seed`` is not an int >= 0.
    """
    children = np.random.SeedSequence(check_seed(root_seed)).spawn(n)
    return [int(child.generate_state(1)[0]) for child in children]


def collection_seed(root_seed: int) -> int:
    """The seed of data collection: a child of ``root_seed`` distinct from every agent's
    (agents get the children 0, 1, ... of :func:`derive_seeds`)."""
    child = np.random.SeedSequence(check_seed(root_seed), spawn_key=(_COLLECTION_KEY,))
    return int(child.generate_state(1)[0])


class UniformStream:
    """Uniform floats in [0, 1) from a generator, drawn in blocks.

    The i-th value equals the i-th ``rng.random()`` call's (numpy fills a block with the
    same sequence of doubles), so buffering changes nobody's numbers; it cuts the cost of
    a draw from about 0.7 µs (one ``Generator.random()`` call) to about 0.06 µs.
    Nothing else may draw from ``rng`` while the stream is in use.

    Parameters
    ----------
    rng : numpy.random.Generator
    block : int, default 256
        Values drawn at a time.
    """

    __slots__ = ("_block", "_buffer", "rng")

    def __init__(self, rng: np.random.Generator, block: int = 256) -> None:
        self.rng = rng
        self._block = block
        self._buffer: list[float] = []

    def next(self) -> float:
        """The next uniform float in [0, 1)."""
        buffer = self._buffer
        if not buffer:
            buffer.extend(reversed(self.rng.random(self._block).tolist()))
        return buffer.pop()
