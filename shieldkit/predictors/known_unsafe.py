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
_FLOAT64 = np.dtype(np.float64)
# Hash buckets: 8 to 16 per known state, at most 2**22 (16 MB of int32).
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

    ``-0.0`` hashes as ``0.0`` (rows are compared with ``==`` afterwards). Each value's
    bit pattern is folded (high half into the low half: small integers as floats have
    all-zero low bits), multiplied by its column's odd constant and summed over the row;
    a final multiply spreads the sum over the top bits, which pick the bucket. Element
    and column operations only: numpy's reductions and broadcasts over a short last axis
    cost several times more.
    """
    bits = np.add(states, 0.0, dtype=np.float64).view(np.uint64)  # copy, -0.0 -> 0.0
    flat = bits.reshape(-1)
    folded = flat >> np.uint64(32)
    folded ^= flat
    folded = folded.reshape(bits.shape)
    keys = folded[:, 0] * multipliers[0]
    if bits.shape[1] > 1:
        term = np.empty_like(keys)
        for j in range(1, bits.shape[1]):
            np.multiply(folded[:, j], multipliers[j], out=term)
            keys += term
    keys ^= keys >> np.uint64(32)
    keys *= _FINAL_MULTIPLIER
    return keys


def _rows_equal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``(a == b).all(axis=1)`` (so -0.0 equals 0.0, NaN equals nothing);
    column by column for few columns, where it is about 1.5x faster."""
    if a.shape[1] > 8:
        return (a == b).all(axis=1)
    equal = a[:, 0] == b[:, 0]
    for j in range(1, a.shape[1]):
        equal &= a[:, j] == b[:, j]
    return equal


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
        k = len(unique)
        # Two sentinel rows after the k known states: EMPTY (no action unsafe) and
        # SEVERAL (every action a candidate, resolved by a sorted search). States of
        # the sentinels are NaN, equal to nothing.
        self._empty, self._several = k, k + 1
        states_ext = np.full((k + 2, self.n_features), np.nan)
        states_ext[:k] = unique
        masks_ext = np.zeros((k + 2, n_actions), dtype=bool)
        masks_ext[inverse.reshape(-1), np.asarray(actions, dtype=np.intp)] = True
        masks_ext[self._several] = True
        self._states_ext, self._masks_ext = states_ext, masks_ext
        self.states = states_ext[:k]
        self.masks = masks_ext[:k]
        self._n_pairs = int(self.masks.sum())
        self._multipliers = _multipliers(self.n_features)
        keys = _row_keys(unique, self._multipliers) if k else np.zeros(0, np.uint64)
        # Bucket table over the top bits of the key: the row of the only known state in
        # the bucket, or a sentinel.
        bucket_bits = min(max(k.bit_length() + 3, 4), _MAX_BUCKET_BITS)
        self._shift = np.uint64(64 - bucket_bits)
        buckets = keys >> self._shift
        table = np.full(1 << bucket_bits, self._empty, dtype=np.int32)
        table[buckets] = np.arange(k, dtype=np.int32)
        counts = np.bincount(buckets.astype(np.intp), minlength=len(table))
        table[counts > 1] = self._several
        self._buckets = table
        self._keys = keys
        order = np.argsort(keys, kind="stable")
        self._sorted_keys = keys[order]
        self._order = order
        # Distinct known states with equal 64-bit keys: possible, never seen in practice.
        self._duplicate_keys = bool(np.any(self._sorted_keys[1:] == self._sorted_keys[:-1]))
        self._by_bytes = {row.tobytes(): mask
                          for row, mask in zip(self.states, self.masks, strict=True)}

    def __len__(self) -> int:
        return self._n_pairs

    def mask(self, state: np.ndarray) -> np.ndarray | None:
        """Boolean mask (n_actions,) of the actions known unsafe in ``state``, or None."""
        by_bytes = self._by_bytes
        if not by_bytes:
            return None
        if state.dtype is not _FLOAT64:  # builtin dtypes are singletons
            state = state.astype(_FLOAT64)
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
        if not len(self._keys) or not n:
            return np.zeros(n, dtype=bool)
        states, actions = np.asarray(states), np.asarray(actions)
        keys = _row_keys(states, self._multipliers)
        slots = self._buckets[keys >> self._shift]
        cand = np.flatnonzero(self._masks_ext[slots, actions])
        rows = slots[cand]
        result = np.zeros(n, dtype=bool)
        several = rows == self._several
        if several.any():  # buckets shared by known states: binary search on the keys
            self._contains_sorted(states, actions, keys, cand[several], result)
            keep = ~several
            cand, rows = cand[keep], rows[keep]
        result[cand[_rows_equal(self._states_ext[rows], states[cand])]] = True
        return result

    def _contains_sorted(self, states: np.ndarray, actions: np.ndarray, keys: np.ndarray,
                         index: np.ndarray, result: np.ndarray) -> None:
        """``contains`` for the rows ``index`` whose bucket holds several known states."""
        sorted_keys = self._sorted_keys
        pos = np.searchsorted(sorted_keys, keys[index])
        np.minimum(pos, len(sorted_keys) - 1, out=pos)
        found = sorted_keys[pos] == keys[index]
        index, pos = index[found], pos[found]
        if not self._duplicate_keys:  # the key names one known state: compare with it
            rows = self._order[pos]
            hit = self.masks[rows, actions[index]]
            index, rows = index[hit], rows[hit]
            result[index[_rows_equal(self.states[rows], states[index])]] = True
            return
        for i, j in zip(index.tolist(), pos.tolist(), strict=True):
            while j < len(sorted_keys) and sorted_keys[j] == keys[i]:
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
