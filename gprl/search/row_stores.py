"""Where a segment rollout keeps its live rows' states, and how the world model steps them.

:func:`gprl.search.segment_rollout.run_segments` runs the same loop for every model; what a
row's state is differs:

* :class:`FullRows`: each row holds the model's whole state (Markov states, or a history
  model's observation window), stepped as it is;
* :class:`ShortRows`: the model shifts a window it keeps in its rows (``shifts_window``,
  WorldModel's docs), so the rollout keeps the window in a ring
  (:class:`~gprl.search.window_ring.WindowRing`) and each row holds only the newest
  observation and the model's own numbers;
* :class:`TwinGroups`: short rows where the model's step is row-independent as well: one
  state per group of twin rows (:mod:`gprl.search.twin_rows`), stepped once.

Each store books a step (returns, frozen tails, bad rows) with the same float operations in
the same order, so the fitness is the same whichever store a model gets.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from gprl.search.segment_kernels import NO_RING, book_entries_kernels, book_kernel, compact_kernel
from gprl.search.twin_rows import TwinRows, gather_rows
from gprl.search.window_ring import WindowRing, keeps_window

if TYPE_CHECKING:
    from gprl.search.rollout import PopulationRollout

Step = tuple[np.ndarray, torch.Tensor, torch.Tensor]  # next states (numpy rows), rewards, terminals


def row_store(rollout: PopulationRollout, n_policies: int) -> FullRows:
    """The store for ``rollout``'s model, holding ``n_policies`` x start states rows."""
    if not keeps_window(rollout.model, rollout.inputs):
        return FullRows(rollout, n_policies)
    if rollout.twins and getattr(rollout.model, "rows_independent", False) is True:
        return TwinGroups(rollout, n_policies)
    return ShortRows(rollout, n_policies)


class FullRows:
    """Every live row holds a whole model state."""

    ring: WindowRing | None = None

    def __init__(self, rollout: PopulationRollout, n_policies: int) -> None:
        self.rollout = rollout
        start_states = rollout.start_states
        self.n_start = len(start_states)
        self.state_shape = tuple(start_states.shape[1:])
        self.flat_starts = start_states.reshape(self.n_start, -1).cpu().numpy()
        self.states = self._first_states(n_policies)

    def _first_states(self, n_policies: int) -> np.ndarray:
        return np.tile(self.flat_starts, (n_policies, 1))

    def step(self, actions: np.ndarray, bad: np.ndarray, global_rows: np.ndarray) -> Step:
        """The model's step of every live row under its (clipped) action."""
        next_states, rewards, terminals = self.rollout._step(
            torch.from_numpy(self.states).view(len(global_rows), *self.state_shape), torch.from_numpy(actions))
        return next_states.reshape(len(global_rows), -1).contiguous().numpy(), rewards, terminals

    def book(self, step: Step, bad: np.ndarray, global_rows: np.ndarray, segments: tuple[np.ndarray, ...],
             returns: torch.Tensor, invalid: torch.Tensor, discount: float, tail: float, keep: np.ndarray) -> np.ndarray:
        """Book the step into ``returns``; ``keep`` the rows that go on; live rows per segment.

        ``segments`` is ``(starts, counts, policies)``.
        """
        next_values, rewards, terminals = step
        return book_kernel()(next_values, rewards.contiguous().numpy(), terminals.contiguous().numpy(), bad,
                             global_rows, *segments, returns.numpy(), invalid.numpy(), np.float64(discount),
                             np.float64(tail), keep, self._newest_slot())

    def _newest_slot(self) -> np.ndarray:
        return NO_RING

    def advance(self, next_values: np.ndarray) -> None:
        """Take the step's states as the rows' states (no row left)."""
        # a model may hand out a buffer it writes again next step, unless it says otherwise
        fresh = getattr(self.rollout.model, "step_returns_new_states", False) is True
        self.states = next_values if fresh else next_values.copy()

    def compact(self, next_values: np.ndarray, global_rows: np.ndarray, keep: np.ndarray, starts: np.ndarray,
                counts: np.ndarray, new_starts: np.ndarray, n_kept: int) -> np.ndarray:
        """Keep the rows ``keep`` marks, in order; their result rows."""
        self.states, global_rows = compact_kernel()(next_values, global_rows, keep, starts, counts, new_starts, n_kept)
        return global_rows


class ShortRows(FullRows):
    """Rows ``[newest observation, model's own numbers]``; the window in a ring."""

    def _open_ring(self, n_policies: int) -> None:
        model = self.rollout.model
        self.ring = WindowRing(self.flat_starts, n_observations=len(model.state_names), history=int(model.history),
                               n_rows=n_policies * self.n_start)
        self.short_starts = self.ring.newest_rows(self.flat_starts)
        self.unfinished = self.ring.unfinished_start_lags()

    def _first_states(self, n_policies: int) -> np.ndarray:
        self._open_ring(n_policies)
        states = np.tile(self.short_starts, (n_policies, 1))
        self.spare = np.empty_like(states)  # two buffers, alternately the model's input and output
        return states

    def step(self, actions: np.ndarray, bad: np.ndarray, global_rows: np.ndarray) -> Step:
        n_live = len(global_rows)
        next_states, rewards, terminals = self.rollout._step(
            torch.from_numpy(self.states), torch.from_numpy(actions), self.rollout.model.step_newest,
            out=torch.from_numpy(self.spare[:n_live]))
        self.spare = self.states  # the next step writes over this step's rows
        self._mark_unfinished_starts(bad, global_rows)
        return next_states.reshape(n_live, -1).contiguous().numpy(), rewards, terminals

    def _mark_unfinished_starts(self, bad: np.ndarray, global_rows: np.ndarray) -> None:
        if self.ring.step == 0 and self.unfinished.any():  # full rows would return these lags at the first step
            bad |= self.unfinished[global_rows % self.n_start]

    def _newest_slot(self) -> np.ndarray:
        return self.ring.next_slot()  # the book pass stores the new observations there

    def compact(self, next_values: np.ndarray, global_rows: np.ndarray, keep: np.ndarray, starts: np.ndarray,
                counts: np.ndarray, new_starts: np.ndarray, n_kept: int) -> np.ndarray:
        self.ring.keep(np.flatnonzero(keep))
        return super().compact(next_values, global_rows, keep, starts, counts, new_starts, n_kept)


class TwinGroups(ShortRows):
    """Short rows, one state per group of twin rows: the model steps each group's leader."""

    def _first_states(self, n_policies: int) -> np.ndarray:
        self._open_ring(n_policies)
        n_rows = n_policies * self.n_start
        self.twins = TwinRows(n_rows, self.n_start)
        self.source = np.arange(n_rows, dtype=np.int64) % self.n_start  # row -> its group's state
        states = np.empty((n_rows, self.short_starts.shape[1]), dtype=np.float32)
        states[: self.n_start] = self.short_starts
        self.leader_rows = np.empty_like(states)
        self.records = np.empty((n_rows, self.ring.n_observations + 2), dtype=np.float64)  # the book pass's
        return states

    def step(self, actions: np.ndarray, bad: np.ndarray, global_rows: np.ndarray) -> Step:
        n_live = len(global_rows)
        leaders = self.twins.regroup(actions)
        n_leaders = len(leaders)
        rows = gather_rows(self.states, self.source[leaders], self.leader_rows[:n_leaders])
        next_states, rewards, terminals = self.rollout._step(
            torch.from_numpy(rows), torch.from_numpy(gather_rows(actions, leaders)), self.rollout.model.step_newest,
            out=torch.from_numpy(self.states[:n_leaders]))  # the groups' states were read: write over them
        self.source = self.twins.source
        stats = self.rollout.stats
        stats.n_rows_stepped += n_live - n_leaders
        stats.n_twin_rows += n_live - n_leaders
        self._mark_unfinished_starts(bad, global_rows)
        return next_states.reshape(n_leaders, -1).contiguous().numpy(), rewards, terminals

    def book(self, step: Step, bad: np.ndarray, global_rows: np.ndarray, segments: tuple[np.ndarray, ...],
             returns: torch.Tensor, invalid: torch.Tensor, discount: float, tail: float, keep: np.ndarray) -> np.ndarray:
        """Rows read their group's entry: one record each, built by one pass over the entries."""
        next_values, rewards, terminals = step
        newest = self._newest_slot()
        digest, book_entries = book_entries_kernels()
        digest(next_values, rewards.contiguous().numpy(), terminals.contiguous().numpy(), newest.shape[0],
               self.records)
        return book_entries(self.records, bad, global_rows, *segments, returns.numpy(), invalid.numpy(),
                            np.float64(discount), np.float64(tail), keep, newest, self.source)

    def advance(self, next_values: Any) -> None:
        """Nothing to take: the model wrote into the groups' own buffer."""

    def compact(self, next_values: np.ndarray, global_rows: np.ndarray, keep: np.ndarray, starts: np.ndarray,
                counts: np.ndarray, new_starts: np.ndarray, n_kept: int) -> np.ndarray:
        """Rows leave; the groups' states stay where they are (a group whose leader left elects another)."""
        self.ring.keep(np.flatnonzero(keep))
        self.twins.keep(keep)
        self.source = self.source[keep]
        return global_rows[keep]
