"""The compiled passes of a segment rollout (:mod:`gprl.search.segment_rollout`).

Each factory compiles its kernel once (numba, cached on disk) and returns it. No kernel calls
another kernel defined in a factory: numba does not cache such a kernel and would compile it
again in every process.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np


@lru_cache(maxsize=None)
def inputs_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def inputs(states, offsets, used, starts, counts, source, mean, std, normalise, columns):
        """``columns[c, r] = (states[r, source[c]] - mean[c]) / std[c]`` for the ``c`` group ``g`` reads, its rows."""
        for group in prange(starts.shape[0]):
            first, stop = starts[group], starts[group] + counts[group]
            for item in range(offsets[group], offsets[group + 1]):
                column = used[item]
                k = source[column]
                target = columns[column]
                if normalise:
                    m, s = mean[column], std[column]
                    for r in range(first, stop):
                        target[r] = (states[r, k] - m) / s
                else:
                    for r in range(first, stop):
                        target[r] = states[r, k]

    return inputs


@lru_cache(maxsize=None)
def clip_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def clip(actions, low, high):
        """Zero a row's actions if any is not finite (the row is bad), then clip; in place."""
        n_rows, n_actions = actions.shape
        bad = np.zeros(n_rows, dtype=np.bool_)
        for row in prange(n_rows):
            finite = True
            for k in range(n_actions):
                if not np.isfinite(actions[row, k]):
                    finite = False
            bad[row] = not finite
            for k in range(n_actions):
                value = actions[row, k] if finite else np.float32(0.0)
                actions[row, k] = min(max(value, low[k]), high[k])
        return bad

    return clip


NO_RING = np.empty((0, 0), dtype=np.float32)


@lru_cache(maxsize=None)
def book_entries_kernels() -> tuple[Any, Any]:
    """The book pass for rows that read their group's entry (:mod:`gprl.search.twin_rows`)."""
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def digest(next_states, rewards, terminals, n_newest, records):
        """Per entry, what a row reads of it, in one 64-byte record: its first ``n_newest``
        numbers, its reward (0 if it or any number is NaN or infinite) and flags (1: such a
        number, 2: terminal). Twin rows read their group's entry in scattered order: one
        cache line each instead of five."""
        n_values = next_states.shape[1]
        zero = np.float32(0.0)
        for entry in prange(next_states.shape[0]):
            reward = rewards[entry]
            check = zero  # stays 0 unless a number is NaN or infinite (then x * 0 is NaN): no branch per number
            for k in range(n_values):
                check += next_states[entry, k] * zero
            for k in range(n_newest):
                records[entry, k] = next_states[entry, k]
            finite = np.isfinite(reward) and check == zero
            records[entry, n_newest] = reward if finite else 0.0
            records[entry, n_newest + 1] = (0.0 if finite else 1.0) + (2.0 if terminals[entry] else 0.0)

    @njit(parallel=True, cache=True, nogil=True)
    def book_entries(records, bad, global_rows, starts, counts, policies, returns, invalid, discount, tail, keep,
                     newest, source):
        n_newest = newest.shape[0]
        alive = np.zeros(starts.shape[0], dtype=np.int64)
        for group in prange(starts.shape[0]):  # a segment books into its own policy's returns: no races
            first, stop = starts[group], starts[group] + counts[group]
            group_bad = False
            n_alive = 0
            for row in range(first, stop):
                entry = source[row]
                for k in range(n_newest):
                    newest[k, row] = records[entry, k]
                reward, flags = records[entry, n_newest], records[entry, n_newest + 1]
                if flags == 1.0 or flags == 3.0:
                    bad[row] = True
                target = global_rows[row]
                returns[target] += reward * discount
                if flags >= 2.0:
                    returns[target] += reward * tail
                keep[row] = flags < 2.0
                n_alive += 1 if keep[row] else 0
                group_bad = group_bad or bad[row]
            if group_bad:  # (written out in both kernels: numba caches no kernel that calls a closure's function)
                invalid[policies[group]] = True
                for row in range(first, stop):
                    keep[row] = False
                n_alive = 0
            alive[group] = n_alive
        return alive

    return digest, book_entries


@lru_cache(maxsize=None)
def book_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def book(next_states, rewards, terminals, bad, global_rows, starts, counts, policies, returns, invalid,
             discount, tail, keep, newest):
        """Book one step per segment; ``keep`` the rows that go on; their number per segment.

        ``newest`` ``(k, n_rows)``: where the first ``k`` numbers of each row go as well (a
        window ring's slot; ``k = 0`` without one).
        """
        n_values = next_states.shape[1]
        n_newest = newest.shape[0]
        zero = np.float32(0.0)
        alive = np.zeros(starts.shape[0], dtype=np.int64)
        for group in prange(starts.shape[0]):  # a segment books into its own policy's returns: no races
            first, stop = starts[group], starts[group] + counts[group]
            group_bad = False
            n_alive = 0
            for row in range(first, stop):
                reward = rewards[row]
                check = zero  # stays 0 unless a number is NaN or infinite (then x * 0 is NaN): no branch per number
                for k in range(n_values):
                    check += next_states[row, k] * zero
                for k in range(n_newest):
                    newest[k, row] = next_states[row, k]
                if not (np.isfinite(reward) and check == zero):
                    bad[row] = True
                    reward = 0.0
                target = global_rows[row]
                returns[target] += np.float64(reward) * discount
                if terminals[row]:
                    returns[target] += np.float64(reward) * tail
                keep[row] = not terminals[row]
                n_alive += 1 if keep[row] else 0
                group_bad = group_bad or bad[row]
            if group_bad:  # (written out in both kernels: numba caches no kernel that calls a closure's function)
                invalid[policies[group]] = True
                for row in range(first, stop):
                    keep[row] = False
                n_alive = 0
            alive[group] = n_alive
        return alive

    return book


@lru_cache(maxsize=None)
def drop_kernel() -> Any:
    from numba import njit

    @njit(cache=True, nogil=True)
    def drop(pruned, policies, starts, counts, keep, alive):
        """Stop every row of the pruned policies."""
        for group in range(starts.shape[0]):
            if pruned[policies[group]] and alive[group]:
                for row in range(starts[group], starts[group] + counts[group]):
                    keep[row] = False
                alive[group] = 0
        return alive

    return drop


@lru_cache(maxsize=None)
def compact_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def compact(next_states, global_rows, keep, starts, counts, new_starts, n_kept):
        """The kept rows' states and result rows, segment by segment, in order."""
        n_values = next_states.shape[1]
        states = np.empty((n_kept, n_values), dtype=np.float32)
        rows = np.empty(n_kept, dtype=np.int64)
        for group in prange(starts.shape[0]):
            out = new_starts[group]
            for row in range(starts[group], starts[group] + counts[group]):
                if keep[row]:
                    for k in range(n_values):
                        states[out, k] = next_states[row, k]
                    rows[out] = global_rows[row]
                    out += 1
        return states, rows

    return compact
