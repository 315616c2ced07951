"""The hard constraint beside a learned model: (state, action) pairs seen unsafe.

A learned model can misclassify a transition it was trained on. A predictor that keeps
its known-unsafe pairs answers 1.0 for each of them whatever the model says, so a shield
with any threshold below 1 never permits a transition labelled unsafe in its training data.
States match exactly (bit for bit after turning -0.0 into 0.0): this is a guarantee on the
training data, not a generalisation.
"""

from __future__ import annotations

import numpy as np

_MASK64 = (1 << 64) - 1
_FINAL_MULTIPLIER = np.uint64(0xBF58476D1CE4E5B9)
_NEGATIVE_ZERO = np.array([-0.0]).tobytes()
# Hash buckets: about 4 per known state, at most 2**22 (16 MB of int32).
_MAX_BUCKET_BITS = 22


def _multipliers(d: int) -> np.ndarray:
    """``d`` odd 64-bit multipliers, one per column (splitmix64 from a fixed seed)."""
    out, x = [], 0x9E3779B97F4A7C15
    for _ in range(d):
        x = (x + 0x9E3779B97F4A7C15) & _MASK64
        z = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
        out.append((z ^ (z >> 31)) | 1)
    return np.array(out, dtype=np.uint64)


def _row_keys(states: np.ndarray, multipliers: np.ndarray) -> np.ndarray:
    """Deterministic uint64 hash per row of a float array of shape (n, d).

    ``-0.0`` hashes as ``0.0`` (the rows are compared with ``==`` afterwards). Each
    column's bit pattern is folded (high half into low half: small integers as floats
    have all-zero low bits), multiplied by its own odd constant and summed; a final
    mix spreads the sum over the top bits, which pick the bucket. Column by column,
    because numpy's reduction over a short axis costs several times more.
    """
    bits = np.add(states, 0.0, dtype=np.float64).view(np.uint64)  # copy, -0.0 -> 0.0
    folded = bits >> np.uint64(32)
    folded ^= bits
    folded *= multipliers
    keys = folded[:, 0].copy()
    for j in range(1, folded.shape[1]):
        keys += folded[:, j]
    keys ^= keys >> np.uint64(29)
    keys *= _FINAL_MULTIPLIER
    keys ^= keys >> np.uint64(32)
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
        self._multipliers = _multipliers(self.n_features)
        keys = (_row_keys(unique, self._multipliers) if len(unique)
                else np.zeros(0, np.uint64))
        self._keys = keys
        # Bucket table over the top bits of the key: the row of the only known state in
        # that bucket, -1 for none, -2 for several (resolved by a sorted search).
        bucket_bits = min(max(int(len(unique)).bit_length() + 2, 4), _MAX_BUCKET_BITS)
        self._shift = np.uint64(64 - bucket_bits)
        buckets = keys >> self._shift
        table = np.full(1 << bucket_bits, -1, dtype=np.int32)
        table[buckets] = np.arange(len(unique), dtype=np.int32)
        counts = np.bincount(buckets.astype(np.intp), minlength=len(table))
        table[counts > 1] = -2
        self._buckets = table
        order = np.argsort(keys, kind="stable")
        self._sorted_keys = keys[order]
        self._order = order
        self._by_bytes = {row.tobytes(): mask for row, mask in zip(unique, masks, strict=True)}

    def __len__(self) -> int:
        return int(self.masks.sum())

    def mask(self, state: np.ndarray) -> np.ndarray | None:
        """Boolean mask (n_actions,) of the actions known unsafe in ``state``, or None."""
        by_bytes = self._by_bytes
        if not by_bytes:
            return None
        if state.dtype != np.float64:
            state = state.astype(np.float64)
        key = state.tobytes()
        mask = by_bytes.get(key)
        if mask is None and _NEGATIVE_ZERO in key:  # rare: -0.0 is stored as 0.0
            mask = by_bytes.get((state + 0.0).tobytes())
        return mask

    def contains(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Boolean array (n,): whether each (state, action) pair is known unsafe.

        Vectorised: hash every row, look its bucket up, and compare exactly only the rows
        whose bucket holds a known state that has the row's action unsafe.
        """
        n = len(states)
        result = np.zeros(n, dtype=bool)
        if not len(self._keys) or not n:
            return result
        keys = _row_keys(states, self._multipliers)
        slots = self._buckets[keys >> self._shift]
        single = np.flatnonzero(slots >= 0)
        if len(single):
            rows = slots[single]
            actions = np.asarray(actions)
            hit = self.masks[rows, actions[single]] & (self._keys[rows] == keys[single])
            cand, rows = single[hit], rows[hit]
            if len(cand):
                equal = (self.states[rows] == states[cand]).all(axis=1)  # -0.0 == 0.0
                result[cand[equal]] = True
        several = np.flatnonzero(slots == -2)
        if len(several):  # buckets shared by known states: binary search on the keys
            self._contains_sorted(states, actions, keys, several, result)
        return result

    def _contains_sorted(self, states, actions, keys, index, result) -> None:
        sorted_keys, k = self._sorted_keys, len(self._sorted_keys)
        pos = np.searchsorted(sorted_keys, keys[index])
        for i, j in zip(index.tolist(), pos.tolist(), strict=True):
            while j < k and sorted_keys[j] == keys[i]:
                row = self._order[j]
                if (self.states[row] == states[i]).all():
                    result[i] = self.masks[row, actions[i]]
                    break
                j += 1

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The data to save: unique states (k, d) and their masks (k, n_actions)."""
        return {"known_unsafe_states": self.states, "known_unsafe_masks": self.masks}

    @classmethod
    def from_arrays(cls, states: np.ndarray, masks: np.ndarray) -> KnownUnsafePairs:
        rows, actions = np.nonzero(masks)
        return cls(states[rows].reshape(-1, states.shape[1]), actions, masks.shape[1])
