"""The hard constraint beside a learned model: (state, action) pairs seen unsafe.

A learned model can misclassify a transition it was trained on. A predictor that keeps
its known-unsafe pairs answers 1.0 for each of them whatever the model says, so a shield
with any threshold below 1 never permits a transition labelled unsafe in its training data.
States match exactly (bit for bit after turning -0.0 into 0.0): this is a guarantee on the
training data, not a generalisation.
"""

from __future__ import annotations

import numpy as np

# Odd 64-bit multipliers for hashing the bit patterns of a row; any collision is resolved
# by comparing the rows exactly, so they only affect speed.
_MULTIPLIERS = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9,
                         0xD6E8FEB86659FD93, 0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53,
                         0x27D4EB2F165667C5, 0x94D049BB133111EB], dtype=np.uint64)


def _row_keys(states: np.ndarray) -> np.ndarray:
    """Deterministic uint64 hash per row of a float64 array of shape (n, d)."""
    bits = np.ascontiguousarray(states + 0.0).view(np.uint64)
    d = bits.shape[1]
    mult = np.resize(_MULTIPLIERS, d)
    with np.errstate(over="ignore"):
        keys = (bits * mult).sum(axis=1, dtype=np.uint64)
        keys ^= keys >> np.uint64(31)
    return keys


class KnownUnsafePairs:
    """Exact set of (state, action) pairs labelled unsafe.

    Parameters
    ----------
    states : ndarray of shape (m, n_features)
        States of the unsafe transitions (repeats allowed).
    actions : ndarray of shape (m,)
    n_actions : int
    """

    def __init__(self, states: np.ndarray, actions: np.ndarray, n_actions: int):
        states = np.ascontiguousarray(np.asarray(states, dtype=np.float64) + 0.0)
        self.n_actions = n_actions
        self.n_features = states.shape[1]
        unique, inverse = (np.unique(states, axis=0, return_inverse=True)
                           if len(states) else (states, np.zeros(0, np.intp)))
        masks = np.zeros((len(unique), n_actions), dtype=bool)
        masks[inverse.reshape(-1), np.asarray(actions, dtype=np.intp)] = True
        self.states = unique
        self.masks = masks
        keys = _row_keys(unique) if len(unique) else np.zeros(0, np.uint64)
        order = np.argsort(keys, kind="stable")
        self._sorted_keys = keys[order]
        self._order = order
        self._by_bytes = {row.tobytes(): mask for row, mask in zip(unique, masks, strict=True)}

    def __len__(self) -> int:
        return int(self.masks.sum())

    def mask(self, state: np.ndarray) -> np.ndarray | None:
        """Boolean mask (n_actions,) of the actions known unsafe in ``state``, or None."""
        if not self._by_bytes:
            return None
        return self._by_bytes.get((state + 0.0).tobytes())

    def contains(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Boolean array (n,): whether each (state, action) pair is known unsafe."""
        result = np.zeros(len(states), dtype=bool)
        if not len(self._sorted_keys):
            return result
        keys = _row_keys(states)
        pos = np.searchsorted(self._sorted_keys, keys)
        pos_clipped = np.minimum(pos, len(self._sorted_keys) - 1)
        candidates = np.flatnonzero(self._sorted_keys[pos_clipped] == keys)
        for i in candidates:  # few: only rows whose hash matches a known-unsafe state
            j = pos_clipped[i]
            while j < len(self._sorted_keys) and self._sorted_keys[j] == keys[i]:
                row = self._order[j]
                if np.array_equal(self.states[row], states[i] + 0.0):
                    result[i] = self.masks[row, actions[i]]
                    break
                j += 1
        return result

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The data to save: unique states (k, d) and their masks (k, n_actions)."""
        return {"known_unsafe_states": self.states, "known_unsafe_masks": self.masks}

    @classmethod
    def from_arrays(cls, states: np.ndarray, masks: np.ndarray) -> KnownUnsafePairs:
        rows, actions = np.nonzero(masks)
        return cls(states[rows].reshape(-1, states.shape[1]), actions, masks.shape[1])
