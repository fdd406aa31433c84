"""Twin rows: rollout rows in the same state under the same action, stepped by the model once.

In a late paper generation most policies are local-search copies of a few best ones that
differ only in their constants, and their actions often coincide exactly: clipped at a bound,
or with a constant that the expression does not use where it matters. Two rows of one start
state that received the same actions so far are in the same state, bit for bit, and if they
get the same action again they reach the same next state. Measured on late paper
generations, only 45 % (IB), 46 % (CPB) and 63 % (MC) of the (state, clipped action) rows a
model step received were distinct.

So every live row has a *leader*: a row in the very same state (itself, for a leader). Each
step, after the actions are known, a follower whose action differs from its leader's in any
bit leaves the group and joins (or founds) the group of the rows that left it with the same
action. The groups are then exactly the rows with one start state and one action history
(a test holds them to that). The world model steps each group's leader once; the rollout
stores one state per group and each row reads its group's (``source``). Only for a model
that says ``rows_independent`` (a row's result does not depend on the other rows of the
batch; the rolling model's compiled kernel): then every number, and every return, is that
of stepping all rows.

Where it is used. The segment rollout of a model that keeps its window outside the model
rows (:mod:`gprl.search.window_ring`, the IB's rolling model): a late IB paper generation
took 14.1 s instead of 20.6 s, the model 5.5 s instead of 12.2 s, the bookkeeping 2.9 s
instead of 2.4 s (2-core machine, idle, same fitness digest). For the cheap Markov models
(a cart-pole step is a few small layers) regrouping, gathering and spreading rows cost
more than the model rows saved (measured on a late CPB generation with per-row states:
model 2.7 -> 1.35 s, bookkeeping 1.3 -> 4.1 s), so they step every row.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

class TwinRows:
    """The leader of every live row of a rollout whose rows are policy-major over ``n_start``
    start states: at the start, every row follows the first policy's row of its start state."""

    def __init__(self, n_rows: int, n_start: int) -> None:
        self.leader = np.arange(n_rows, dtype=np.int64) % n_start

    def regroup(self, actions: np.ndarray) -> np.ndarray:
        """Regroup after this step's (clipped) actions ``(n_rows, n_actions)`` float32; the
        leaders' row indices, ascending."""
        n_rows = len(self.leader)
        leaders, self._source = np.empty(n_rows, dtype=np.int64), np.empty(n_rows, dtype=np.int64)
        bits = np.ascontiguousarray(actions, dtype=np.float32).view(np.int32)
        # Separate launches: numba does not cache a function that calls a parallel one.
        leave_marks, regroup, index_leaders, follow = _regroup_kernels()
        leaving = np.empty(n_rows, dtype=np.bool_)
        if leave_marks(self.leader, bits, leaving):
            regroup(self.leader, bits, leaving)
        n_leaders = index_leaders(self.leader, leaders, self._source)
        follow(self.leader, self._source)
        return leaders[:n_leaders]

    @property
    def source(self) -> np.ndarray:
        """Per row, its leader's position among the leaders :meth:`regroup` returned."""
        return self._source

    def keep(self, keep: np.ndarray) -> None:
        """Keep the rows ``keep`` marks (in order); a group whose leader left elects its first kept row."""
        self.leader = _keep_kernel()(self.leader, keep)


def gather_rows(values: np.ndarray, index: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``values[index]`` along the first axis (into ``out`` if given), on all threads:
    numpy's ``take`` copies row by row on one."""
    if out is None:
        out = np.empty((len(index),) + values.shape[1:], dtype=values.dtype)
    if len(index):
        _gather_kernel()(np.ascontiguousarray(values).reshape(len(values), -1), index, out.reshape(len(index), -1))
    return out


@lru_cache(maxsize=None)
def _regroup_kernels() -> tuple[Any, ...]:
    """The regrouping passes, each launched from Python: numba caches no kernel that calls
    another kernel of a closure (it would compile them again in every process)."""
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def leave_marks(leader, bits, leaving):
        """Mark the followers whose action differs from their leader's; how many."""
        n_leaving = 0
        for row in prange(leader.shape[0]):  # leaders never change here: no races
            head = leader[row]
            differs = False
            if head != row:
                for k in range(bits.shape[1]):
                    differs = differs or bits[row, k] != bits[head, k]
            leaving[row] = differs
            n_leaving += 1 if differs else 0
        return n_leaving

    @njit(cache=True, nogil=True)
    def regroup(leader, bits, leaving):
        """Move each marked row into the group of the marked rows that left the same leader
        with the same action; the first of them (in row order) leads it."""
        n_leaving = 0
        for row in range(leader.shape[0]):
            n_leaving += 1 if leaving[row] else 0
        size = 1
        while size < 2 * n_leaving:
            size *= 2
        table = np.full(size, -1, dtype=np.int64)  # new leader rows, found by (old leader, action)
        old = leader.copy()
        for row in range(leader.shape[0]):
            if not leaving[row]:
                continue
            h = np.uint64(old[row]) * np.uint64(0x9E3779B97F4A7C15)
            for k in range(bits.shape[1]):
                h = (h ^ np.uint64(np.uint32(bits[row, k]))) * np.uint64(0xBF58476D1CE4E5B9)
            slot = np.int64(h >> np.uint64(32)) & (size - 1)
            while True:
                found = table[slot]
                if found < 0:
                    table[slot] = row
                    leader[row] = row
                    break
                match = old[found] == old[row]
                for k in range(bits.shape[1]):
                    match = match and bits[found, k] == bits[row, k]
                if match:
                    leader[row] = found
                    break
                slot = (slot + 1) & (size - 1)

    @njit(cache=True, nogil=True)
    def index_leaders(leader, leaders, source):
        """The leaders in row order; each leader's position among them in ``source``."""
        n_leaders = 0
        for row in range(leader.shape[0]):
            if leader[row] == row:
                source[row] = n_leaders
                leaders[n_leaders] = row
                n_leaders += 1
        return n_leaders

    @njit(parallel=True, cache=True, nogil=True)
    def follow(leader, source):
        """Each follower's leader's position (a leader's entry is final: no races)."""
        for row in prange(leader.shape[0]):
            if leader[row] != row:
                source[row] = source[leader[row]]

    return leave_marks, regroup, index_leaders, follow


@lru_cache(maxsize=None)
def _keep_kernel() -> Any:
    from numba import njit

    @njit(cache=True, nogil=True)
    def keep_rows(leader, keep):
        n_rows = leader.shape[0]
        new_index = np.full(n_rows, -1, dtype=np.int64)
        n_kept = 0
        for row in range(n_rows):
            if keep[row]:
                new_index[row] = n_kept
                n_kept += 1
        elected = np.full(n_rows, -1, dtype=np.int64)  # per old leader that left: its group's new leader
        kept = np.empty(n_kept, dtype=np.int64)
        for row in range(n_rows):
            if not keep[row]:
                continue
            head = leader[row]
            if keep[head]:
                kept[new_index[row]] = new_index[head]
            else:
                if elected[head] < 0:
                    elected[head] = new_index[row]
                kept[new_index[row]] = elected[head]
        return kept

    return keep_rows


@lru_cache(maxsize=None)
def _gather_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def gather(values, index, out):
        for row in prange(index.shape[0]):
            source = index[row]
            for k in range(values.shape[1]):
                out[row, k] = values[source, k]

    return gather
