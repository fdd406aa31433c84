"""Rollouts over live rows only, stored policy by policy (CPU, float32, compiled programs).

:class:`~gprl.search.rollout.PopulationRollout` keeps a dense block, policies x start states,
and masks the rows that have finished. In a late cart-pole generation at the paper's scale
a third of the block is masked (policies fail from different start states at different
steps), yet the interpreter runs every program on every column of its slab, and each step
gathers the live rows for the world model and scatters them back. Here only live rows are
stored: one contiguous *segment* per policy, in start-state order. Each step

1. the programs run on their own policy's segment only
   (:meth:`~gprl.search.programs.TreePrograms.evaluate_segments`), writing the actions in
   the rows' order, which is already the world model's input order;
2. :func:`clip_actions` zeroes non-finite actions (marking their rows bad) and clips;
3. the world model steps every stored row; no gather;
4. :func:`book_segments` books rewards and frozen tails into the returns, exactly as
   :func:`gprl.search.step_kernels.book_step` does, and marks policies with a bad row invalid;
5. :func:`compact_segments` keeps the rows that go on, in order, and the segments shrink.

Every per-row number is computed by the same operation as in the dense block (the world
model and the programs treat rows independently), returns accumulate per (policy, start
state) in step order, and the returns are summed by the same torch call, so fitness values
are bit-for-bit those of the dense path; a test holds the two against each other.
"""

from __future__ import annotations

import time
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from gprl.search.twin_rows import TwinRows, gather_rows
from gprl.search.window_ring import WindowRing, keeps_window

if TYPE_CHECKING:
    from gprl.search.rollout import PopulationRollout, Pruning


def supports_segments(population: Any) -> bool:
    """Whether a batch of policies can act on per-policy segments (compiled tree programs can)."""
    return callable(getattr(population, "evaluate_segments", None))


def run_segments(rollout: PopulationRollout, population: Any, n_policies: int,
                 pruning: Pruning | None, prune: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Roll ``n_policies`` policies out from ``rollout.start_states``; the dense path's results.

    Returns:
        Returns per (policy, start state) row (float64 tensor), invalid and pruned flags per policy.
    """
    stats = rollout.stats
    start_states = rollout.start_states
    n_start, state_shape = len(start_states), tuple(start_states.shape[1:])
    n_values = int(np.prod(state_shape, dtype=np.int64))
    n_rows = n_policies * n_start
    flat_starts = start_states.reshape(n_start, n_values).cpu().numpy()
    ring = twins = source = None
    if keeps_window(rollout.model, rollout.inputs):  # the rollout keeps the window, the model steps short rows
        ring = WindowRing(flat_starts, n_observations=len(rollout.model.state_names),
                          history=int(rollout.model.history), n_rows=n_rows)
        short_starts = ring.newest_rows(flat_starts)
        unfinished = ring.unfinished_start_lags()
        step_rows = rollout.model.step_newest
        if rollout.twins and getattr(rollout.model, "rows_independent", False) is True:
            # one state per group of twin rows, stepped once; source: each row's group
            twins = TwinRows(n_rows, n_start)
            states = np.empty((n_rows, short_starts.shape[1]), dtype=np.float32)
            states[:n_start] = short_starts
            source = np.arange(n_rows, dtype=np.int64) % n_start
            lead_in = np.empty_like(states)
            records = np.empty((n_rows, ring.n_observations + 2), dtype=np.float64)  # the book pass's scratch
        else:
            states = np.tile(short_starts, (n_policies, 1))
            spare = np.empty_like(states)  # two buffers of short rows, alternately the model's input and output
    else:
        states = np.tile(flat_starts, (n_policies, 1))
        step_rows = None
    global_rows = np.arange(n_rows, dtype=np.int64)
    starts = np.arange(n_policies, dtype=np.int64) * n_start
    counts = np.full(n_policies, n_start, dtype=np.int64)
    policies = np.arange(n_policies, dtype=np.int64)  # group (slab of the population) -> policy
    returns = torch.zeros(n_rows, dtype=torch.float64)
    invalid = torch.zeros(n_policies, dtype=torch.bool)
    pruned = torch.zeros(n_policies, dtype=torch.bool)
    low, high = (bound.astype(np.float32) for bound in rollout._action_bounds)
    inputs = _InputBuffer(rollout, population, n_rows)
    for step in range(rollout.horizon):
        n_live = len(global_rows)
        started = time.perf_counter()
        columns = inputs.fill(population, states, state_shape, starts, counts, ring, global_rows)
        actions = population.evaluate_segments(columns, starts, counts)
        stats.seconds_interpreter += time.perf_counter() - started
        bad = _clip_kernel()(actions, low, high)
        if twins is not None:  # the model steps each group's leader: its state, its action
            leaders = twins.regroup(actions)
            n_leaders = len(leaders)
            lead_rows = gather_rows(states, source[leaders], lead_in[:n_leaders])
            next_states, rewards, terminals = rollout._step(
                torch.from_numpy(lead_rows), torch.from_numpy(gather_rows(actions, leaders)), step_rows,
                out=torch.from_numpy(states[:n_leaders]))  # the groups' states were read: write over them
            source = twins.source
            stats.n_rows_stepped += n_live - n_leaders
            stats.n_twin_rows += n_live - n_leaders
        elif ring is None:
            next_states, rewards, terminals = rollout._step(torch.from_numpy(states).view(n_live, *state_shape),
                                                            torch.from_numpy(actions))
        else:
            next_states, rewards, terminals = rollout._step(torch.from_numpy(states), torch.from_numpy(actions),
                                                            step_rows, out=torch.from_numpy(spare[:n_live]))
            spare = states  # the next step writes over this step's rows
        if ring is not None and step == 0 and unfinished.any():  # the full rows would return these lags now
            bad |= unfinished[global_rows % n_start]
        next_values = next_states.reshape(len(next_states), -1).contiguous().numpy()
        keep = np.empty(n_live, dtype=np.bool_)
        newest = _NO_RING if ring is None else ring.next_slot()  # the book pass also stores the new observations
        discount, tail = np.float64(rollout._discounts[step]), np.float64(rollout._tails[step])
        if source is None:
            alive = _book_kernel()(next_values, rewards.contiguous().numpy(), terminals.contiguous().numpy(), bad,
                                   global_rows, starts, counts, policies, returns.numpy(), invalid.numpy(),
                                   discount, tail, keep, newest)
        else:  # rows read their group's entry: one record each, built by one pass over the entries
            digest, book_entries = _book_entries_kernels()
            digest(next_values, rewards.contiguous().numpy(), terminals.contiguous().numpy(), newest.shape[0], records)
            alive = book_entries(records, bad, global_rows, starts, counts, policies, returns.numpy(), invalid.numpy(),
                                 discount, tail, keep, newest, source)
        if prune and step + 1 < rollout.horizon:
            live = torch.zeros(n_policies, dtype=torch.float64)
            if rollout.max_reward != 0:  # the bound adds max_reward per live row only then
                live[torch.from_numpy(policies)] = torch.from_numpy(alive).to(torch.float64)
            if rollout._mark_hopeless(returns, live, pruned, invalid, pruning, step):
                alive = _drop_kernel()(pruned.numpy(), policies, starts, counts, keep, alive)
        if not alive.any():
            break
        if np.array_equal(alive, counts):  # nothing finished (the IB never does): no compaction
            if twins is None:  # (with twins the model wrote into the groups' own buffer)
                # a model may hand out a buffer it writes again next step, unless it says otherwise
                fresh = getattr(rollout.model, "step_returns_new_states", False) is True
                states = next_values if fresh else next_values.copy()
            continue
        new_starts = np.zeros(len(alive), dtype=np.int64)
        np.cumsum(alive[:-1], out=new_starts[1:])
        if ring is not None:
            ring.keep(np.flatnonzero(keep))
        if twins is not None:  # the groups' states stay where they are; rows leave
            twins.keep(keep)
            global_rows, source = global_rows[keep], source[keep]
        else:
            states, global_rows = _compact_kernel()(next_values, global_rows, keep, starts, counts, new_starts,
                                                    int(alive.sum()))
        starts, counts = new_starts, alive
        if np.count_nonzero(counts) <= 0.75 * len(counts):  # cheap: no tree is parsed again
            started = time.perf_counter()
            kept = np.flatnonzero(counts)
            population = population.subset(kept)
            starts, counts, policies = starts[kept], counts[kept], policies[kept]
            stats.seconds_compile += time.perf_counter() - started
    return returns, invalid, pruned


class _InputBuffer:
    """The policies' inputs of the live rows: for each group, only the columns its trees read,
    normalised as :class:`~gprl.search.inputs.InputColumns` does (same float32 operations),
    column-major.

    An IB policy reads a handful of the 180 lagged variables; building and normalising all of
    them for every row cost four times the world model's step, and even the population's
    union of them (a hundred or so) most of a generation. One buffer serves every step (rows
    only get fewer), so its pages are faulted in once.
    """

    def __init__(self, rollout: PopulationRollout, population: Any, n_rows: int) -> None:
        self.rollout = rollout
        table = getattr(rollout.inputs, "column_table", None)
        self.per_group = table is not None and callable(getattr(population, "used_inputs_by_group", None))
        if self.per_group:
            self.table = table()
            self.buffer = np.empty((len(self.table[0]), n_rows), dtype=np.float32)  # unread columns stay unset

    def fill(self, population: Any, states: np.ndarray, state_shape: tuple[int, ...], starts: np.ndarray,
             counts: np.ndarray, ring: WindowRing | None, global_rows: np.ndarray) -> Any:
        if not self.per_group:
            return self.rollout.inputs(torch.from_numpy(states).view(1, len(states), *state_shape))[0]
        columns = self.buffer[:, : len(states)]
        used = population.used_inputs_by_group()
        if ring is not None:
            return ring.policy_inputs(self.table, used, starts, counts, global_rows, columns).T
        source, mean, std = self.table
        normalise = mean is not None
        if not normalise:
            mean = std = np.zeros(len(source), dtype=np.float32)
        _inputs_kernel()(states, used[0], used[1], starts, counts, source, mean, std, normalise, columns)
        return columns.T


@lru_cache(maxsize=None)
def _inputs_kernel() -> Any:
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
def _clip_kernel() -> Any:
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


_NO_RING = np.empty((0, 0), dtype=np.float32)


@lru_cache(maxsize=None)
def _book_entries_kernels() -> tuple[Any, Any]:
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
def _book_kernel() -> Any:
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
def _drop_kernel() -> Any:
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
def _compact_kernel() -> Any:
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
