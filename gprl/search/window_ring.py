"""The observation window of a history model's rollout, kept by the rollout as a ring.

A rolling IB model's state row is the 30-step observation window (180 numbers) and the
two GRUs' hidden states (32); a step reads only the newest observation and shifts the
window by one lag. Carried through the model, every row's 848 bytes are read and written
at every step (10^8 rows in a paper generation: 170 GB of memory traffic), and a policy's
lagged inputs are picked out of those wide rows. A model that says ``shifts_window``
(WorldModel's docs) lets the rollout keep the window itself instead:

* the model steps short rows ``[newest observation, hidden states]`` (``step_newest``);
* the observations the rollout has produced sit in a ring of ``history`` slots, one
  ``(n_observations, n_rows)`` block per step, variable-major, so a policy's lagged input
  for its segment of rows is one contiguous run;
* lags that reach back before the rollout's first step are read from the start windows,
  which all policies share (no copy per policy).

At step ``t`` (0 = the start window) lag ``L`` is observation ``t - L``: produced by the
rollout when ``t - L >= 1`` (ring slot ``(t - L) % history``), else lag ``L - t`` of the
row's start window. Each number is the one the window would hold, so the policies' inputs
and the model's numbers, hence the fitness, are bit for bit those of the full rows.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np


def keeps_window(model: Any, inputs: Any) -> bool:
    """Whether a rollout can keep ``model``'s window itself (it shifts it, and policy inputs
    come as a column table of its window)."""
    return (getattr(model, "shifts_window", False) is True and callable(getattr(model, "step_newest", None))
            and callable(getattr(inputs, "column_table", None)) and int(getattr(model, "history", 0)) >= 1)


class WindowRing:
    """The window part of ``n_rows`` rollout rows, plus their start windows.

    Args:
        start_states: ``(n_start, state_width)`` float32 model states (window first, lag-major).
        n_observations, history: the window's shape.
        n_rows: rows at the first step (policies x start states, policy-major).
    """

    def __init__(self, start_states: np.ndarray, *, n_observations: int, history: int, n_rows: int) -> None:
        self.n_observations, self.history = n_observations, history
        window = history * n_observations
        # (history, n_observations, n_start): lag, variable, start state
        self.starts = np.ascontiguousarray(
            start_states[:, :window].reshape(len(start_states), history, n_observations).transpose(1, 2, 0))
        self.n_start = len(start_states)
        self.ring = np.empty((history, n_observations, n_rows), dtype=np.float32)
        self.step = 0  # observations produced so far

    def newest_rows(self, start_states: np.ndarray) -> np.ndarray:
        """The start states' short rows ``[newest observation, model's own numbers]``."""
        window = self.history * self.n_observations
        return np.ascontiguousarray(np.concatenate([start_states[:, : self.n_observations], start_states[:, window:]],
                                                   axis=1), dtype=np.float32)

    def unfinished_start_lags(self) -> np.ndarray:
        """Per start state: whether lags 0 .. history - 2 of its window hold a non-finite number.

        The full rows' first step returns those lags (shifted by one) and its bookkeeping
        finds them; the short rows never hold them, so the rollout marks such rows itself.
        """
        shifted = self.starts[: self.history - 1]
        return ~np.isfinite(shifted).all(axis=(0, 1)) if len(shifted) else np.zeros(self.n_start, dtype=np.bool_)

    def next_slot(self) -> np.ndarray:
        """The slot ``(n_observations, n_rows)`` for the observations the rows reach this step;
        the caller fills it (the rollout's book pass reads every number of every row anyway)."""
        self.step += 1
        return self.ring[self.step % self.history, :, :]

    def keep(self, kept_rows: np.ndarray) -> None:
        """Keep only ``kept_rows`` (in order): the rollout compacted its rows."""
        filled = min(self.step, self.history)
        slots = [(self.step - k) % self.history for k in range(filled)]
        ring = np.empty((self.history, self.n_observations, len(kept_rows)), dtype=np.float32)
        for slot in slots:
            np.take(self.ring[slot], kept_rows, axis=1, out=ring[slot])
        self.ring = ring

    def policy_inputs(self, table: tuple[np.ndarray, np.ndarray | None, np.ndarray | None],
                      used: tuple[np.ndarray, np.ndarray], starts: np.ndarray, counts: np.ndarray,
                      global_rows: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Fill ``out[c, rows of group g]`` for the input columns ``c`` each group reads.

        ``table`` is :meth:`InputColumns.column_table <gprl.search.inputs.InputColumns.column_table>`
        (window column, mean, std per input); ``used`` is the programs' ``used_inputs_by_group``.
        """
        source, mean, std = table
        normalise = mean is not None
        if not normalise:
            mean = std = np.zeros(len(source), dtype=np.float32)
        _ring_inputs_kernel()(self.ring, self.starts, self.step, self.history, self.n_observations, self.n_start,
                              source, mean, std, normalise, used[0], used[1], starts, counts, global_rows, out)
        return out


@lru_cache(maxsize=None)
def _ring_inputs_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def ring_inputs(ring, start_windows, step, history, n_observations, n_start, source, mean, std, normalise,
                    offsets, used, starts, counts, global_rows, out):
        """``out[c, r] = (window[r, source[c]] - mean[c]) / std[c]`` for the columns group ``g`` reads, its rows."""
        for group in prange(starts.shape[0]):
            first, n_rows = starts[group], counts[group]
            for item in range(offsets[group], offsets[group + 1]):
                column = used[item]
                lag, variable = source[column] // n_observations, source[column] % n_observations
                m, s = mean[column], std[column]
                target = out[column]
                produced = step - lag  # the observation this lag is, counted from the start window's newest
                if produced >= 1:
                    values = ring[produced % history, variable]
                    for r in range(first, first + n_rows):
                        target[r] = (values[r] - m) / s if normalise else values[r]
                else:
                    values = start_windows[-produced, variable]
                    for r in range(first, first + n_rows):
                        value = values[global_rows[r] % n_start]
                        target[r] = (value - m) / s if normalise else value

    return ring_inputs
