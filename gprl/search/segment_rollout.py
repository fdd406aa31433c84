"""Rollouts over live rows only, stored policy by policy (CPU, float32, compiled programs).

:class:`~gprl.search.rollout.PopulationRollout` keeps a dense block, policies x start states,
and masks the rows that have finished. In a late cart-pole generation at the paper's scale
a third of the block is masked (policies fail from different start states at different
steps), yet the interpreter runs every program on every column of its slab, and each step
gathers the live rows for the world model and scatters them back. Here only live rows are
stored: one contiguous *segment* per policy, in start-state order. Each step

1. each policy's segment gets the inputs its own trees read, and the programs run on it
   only (:meth:`~gprl.search.programs.TreePrograms.evaluate_segments`), writing the
   actions in the rows' order, which is already the world model's input order;
2. a compiled pass zeroes non-finite actions (marking their rows bad) and clips;
3. the world model steps the rows (:mod:`gprl.search.row_stores`: whole states; short rows
   with the window kept in a ring; or one row per group of twin rows);
4. a compiled pass books rewards and frozen tails into the returns, exactly as
   :func:`gprl.search.step_kernels.book_step` does, and marks policies with a bad row invalid;
5. the rows that go on are kept, in order, and the segments shrink
   (:mod:`gprl.search.segment_kernels` holds the passes).

Every per-row number is computed by the same operation as in the dense block (the world
model and the programs treat rows independently), returns accumulate per (policy, start
state) in step order, and the returns are summed by the same torch call, so fitness values
are bit-for-bit those of the dense path; a test holds the two against each other.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from gprl.search.row_stores import FullRows, row_store
from gprl.search.segment_kernels import clip_kernel, drop_kernel, inputs_kernel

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
    n_start = len(rollout.start_states)
    n_rows = n_policies * n_start
    rows = row_store(rollout, n_policies)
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
        started = time.perf_counter()
        columns = inputs.fill(population, rows, starts, counts, global_rows)
        actions = population.evaluate_segments(columns, starts, counts)
        stats.seconds_interpreter += time.perf_counter() - started
        bad = clip_kernel()(actions, low, high)
        result = rows.step(actions, bad, global_rows)
        keep = np.empty(len(global_rows), dtype=np.bool_)
        alive = rows.book(result, bad, global_rows, (starts, counts, policies), returns, invalid,
                          rollout._discounts[step], rollout._tails[step], keep)
        if prune and step + 1 < rollout.horizon:
            live = torch.zeros(n_policies, dtype=torch.float64)
            if rollout.max_reward != 0:  # the bound adds max_reward per live row only then
                live[torch.from_numpy(policies)] = torch.from_numpy(alive).to(torch.float64)
            if rollout._mark_hopeless(returns, live, pruned, invalid, pruning, step):
                alive = drop_kernel()(pruned.numpy(), policies, starts, counts, keep, alive)
        if not alive.any():
            break
        if np.array_equal(alive, counts):  # nothing finished (the IB never does): no compaction
            rows.advance(result[0])
            continue
        new_starts = np.zeros(len(alive), dtype=np.int64)
        np.cumsum(alive[:-1], out=new_starts[1:])
        global_rows = rows.compact(result[0], global_rows, keep, starts, counts, new_starts, int(alive.sum()))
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

    def fill(self, population: Any, rows: FullRows, starts: np.ndarray, counts: np.ndarray,
             global_rows: np.ndarray) -> Any:
        states = rows.states
        if not self.per_group:
            return self.rollout.inputs(torch.from_numpy(states[: len(global_rows)]).view(
                1, len(global_rows), *rows.state_shape))[0]
        columns = self.buffer[:, : len(global_rows)]
        used = population.used_inputs_by_group()
        if rows.ring is not None:
            return rows.ring.policy_inputs(self.table, used, starts, counts, global_rows, columns).T
        source, mean, std = self.table
        normalise = mean is not None
        if not normalise:
            mean = std = np.zeros(len(source), dtype=np.float32)
        inputs_kernel()(states, used[0], used[1], starts, counts, source, mean, std, normalise, columns)
        return columns.T
