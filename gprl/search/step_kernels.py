"""The per-row bookkeeping of a rollout step as two compiled passes (CPU, numba).

Around each world-model call, :class:`~gprl.search.rollout.PopulationRollout` picks the live
rows of its block, checks and clips their actions, and afterwards books rewards, stores the
next states and freezes finished rows. As torch operations that is some twenty passes over
the block per step (gathers, reductions, masks, scatters), which in a late paper-scale
cart-pole generation cost as much as the world model itself. Here each side of the model
call is one pass over the rows:

* :func:`gather_live_rows` -- the live rows' states and actions; a row whose actions are
  not all finite gets zero actions and is reported bad; actions are clipped to the bounds;
* :func:`book_step` -- a row whose next state or reward is not finite gets zeros and is
  reported bad; ``returns[g] += reward * discount``, the frozen tail ``reward * tail`` for
  rows that became terminal, which also leave the live rows; policies with a bad row are
  invalid and all their rows stop.

Both compute exactly what the torch operations they replace compute (float32 clipping,
float64 accumulation in the same order), so fitness values do not change.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from typing import Any

import numpy as np


def available() -> bool:
    """Whether the kernels can run (numba installed)."""
    return importlib.util.find_spec("numba") is not None


def gather_live_rows(active: np.ndarray, states: np.ndarray, actions: np.ndarray, low: np.ndarray,
                     high: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Live rows of a block and their model inputs.

    Args:
        active: ``(n_rows,)`` bool, the block's live rows (flattened policies x columns).
        states: ``(n_rows, n_state_values)`` float32; actions ``(n_rows, n_actions)`` float32.
        low, high: ``(n_actions,)`` float32 action bounds.

    Returns:
        ``rows`` (int64 positions of the live rows), their states, their checked and clipped
        actions, and ``bad`` (bool per live row: an action was NaN or infinite).
    """
    return _gather_kernel()(active, states, actions, low, high)


def book_step(rows: np.ndarray, next_states: np.ndarray, rewards: np.ndarray, terminals: np.ndarray,
              bad: np.ndarray, states: np.ndarray, active: np.ndarray, global_rows: np.ndarray,
              policy_ids: np.ndarray, returns: np.ndarray, invalid: np.ndarray, discount: float,
              tail: float) -> bool:
    """Book one model step of the live ``rows`` into the block and the returns (in place).

    Args:
        rows, bad: from :func:`gather_live_rows` (``bad`` is extended here).
        next_states: ``(n_live, n_state_values)`` float32; rewards ``(n_live,)`` (float32 or
            float64); terminals bool ``(n_live,)``.
        states, active: the block's states ``(n_rows, n_state_values)`` and live flags
            ``(n_rows,)``, rows policy-major, updated in place.
        global_rows: per block row, its row of ``returns``.
        policy_ids: per block policy (``n_rows // n_columns`` of them), its index into ``invalid``.
        returns: float64 discounted returns per (policy, start state); invalid: bool per policy.
        discount, tail: this step's discount and the discount mass of all later steps.

    Returns:
        Whether any policy became invalid (its rows are then no longer live).
    """
    return _book_kernel()(rows, next_states, rewards, terminals, bad, states, active, global_rows, policy_ids,
                          returns, invalid, np.float64(discount), np.float64(tail))


def live_columns_and_policies(active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which columns (start states) and which policies of a ``(n_policies, n_columns)`` block still live."""
    return _live_kernel()(active)


@lru_cache(maxsize=None)
def _gather_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def gather(active, states, actions, low, high):
        rows = np.flatnonzero(active)
        n_live = rows.shape[0]
        n_values, n_actions = states.shape[1], actions.shape[1]
        live_states = np.empty((n_live, n_values), dtype=np.float32)
        live_actions = np.empty((n_live, n_actions), dtype=np.float32)
        bad = np.zeros(n_live, dtype=np.bool_)
        for item in prange(n_live):
            row = rows[item]
            for k in range(n_values):
                live_states[item, k] = states[row, k]
            finite = True
            for k in range(n_actions):
                if not np.isfinite(actions[row, k]):
                    finite = False
            bad[item] = not finite
            for k in range(n_actions):
                value = actions[row, k] if finite else np.float32(0.0)
                live_actions[item, k] = min(max(value, low[k]), high[k])
        return rows, live_states, live_actions, bad

    return gather


@lru_cache(maxsize=None)
def _book_kernel() -> Any:
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def book(rows, next_states, rewards, terminals, bad, states, active, global_rows, policy_ids, returns,
             invalid, discount, tail):
        n_values = next_states.shape[1]
        n_columns = active.shape[0] // max(policy_ids.shape[0], 1)
        n_bad = 0
        for item in prange(rows.shape[0]):  # every live row books into its own return: no races
            row = rows[item]
            reward = rewards[item]
            finite = bool(np.isfinite(reward))
            for k in range(n_values):
                if not np.isfinite(next_states[item, k]):
                    finite = False
            if not finite:
                bad[item] = True
                reward = 0.0
            target = global_rows[row]
            returns[target] += np.float64(reward) * discount
            for k in range(n_values):
                states[row, k] = next_states[item, k] if finite else np.float32(0.0)
            if terminals[item]:
                returns[target] += np.float64(reward) * tail
                active[row] = False
            if bad[item]:
                n_bad += 1
                invalid[policy_ids[row // n_columns]] = True  # every writer writes True
        if n_bad:
            for row in prange(active.shape[0]):
                if invalid[policy_ids[row // n_columns]]:
                    active[row] = False
        return n_bad > 0

    return book


@lru_cache(maxsize=None)
def _live_kernel() -> Any:
    from numba import njit

    @njit(cache=True, nogil=True)
    def live(active):
        n_policies, n_columns = active.shape
        columns = np.zeros(n_columns, dtype=np.bool_)
        policies = np.zeros(n_policies, dtype=np.bool_)
        for policy in range(n_policies):
            for column in range(n_columns):
                if active[policy, column]:
                    columns[column] = True
                    policies[policy] = True
        return columns, policies

    return live
