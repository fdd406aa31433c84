"""The one start-state sampler, shared by the policy search and the evaluation.

Every policy of a search is scored from the same fixed set of start states, and a front is
then evaluated from a fresh set drawn the same way; both go through
:func:`sample_start_states`, so "data" means the same thing on the model and on the real
dynamics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

START_STATE_PROTOCOLS = ("initial", "data")


def sample_start_states(
    protocol: str,
    *,
    n: int,
    rng: np.random.Generator | int | None,
    physics: Any = None,
    transitions: Any = None,
    history: int | None = None,
) -> np.ndarray:
    """Draw ``n`` start states by the ``"initial"`` or the ``"data"`` protocol.

    ``"initial"`` draws from ``physics.sample_initial``, the benchmark's start distribution.
    ``"data"`` draws rows of the batch data uniformly *without* replacement while ``n`` is
    at most the number of rows, and with replacement only beyond that: the paper's CPB
    figures imply distinct data states wherever the batch allows, and a repeated state
    would weigh twice in every model return. The draw is one ``rng.choice`` over the rows,
    so a seed gives the same states in the search and in the evaluation (and the search's
    states, hence its fronts, stay those of earlier gprl versions).

    Args:
        protocol: ``"initial"`` or ``"data"``.
        n: number of start states, positive.
        rng: a generator or a seed; evaluate from another one than the search used.
        physics: the benchmark's pure physics, for ``"initial"``.
        transitions: a ``Transitions``, for ``"data"``.
        history: window length for history models; default ``transitions.history``. With
            ``history > 0`` the result holds the rows' windows, ``(n, history, n_states)``;
            otherwise states, ``(n, n_states)``.

    Raises:
        ValueError: an unknown protocol, a non-positive ``n``, ``"initial"`` without physics
            or with a history, or ``"data"`` without (or with empty) transitions.
    """
    rng = np.random.default_rng(rng)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}.")
    if protocol == "initial":
        return _initial_states(physics, n, rng, history)
    if protocol == "data":
        return _data_states(transitions, n, rng, history)
    raise ValueError(
        f"protocol must be one of {', '.join(START_STATE_PROTOCOLS)}, got {protocol!r}."
    )


def _initial_states(
    physics: Any, n: int, rng: np.random.Generator, history: int | None
) -> np.ndarray:
    if physics is None:
        raise ValueError(
            'start-state protocol "initial" samples the start distribution of a benchmark with pure '
            "physics (mountain car, cart-pole), and these data name none (or one without physics). "
            'Draw the start states from the batch data with start_states="data" (--start-states data '
            "on the command line), or name the benchmark the data come from (Transitions.load(..., "
            "benchmark=...), gprl fit --benchmark NAME, or the benchmark of gprl run)."
        )
    if history:
        raise ValueError(
            f'start-state protocol "initial" gives single states but history={history}; use '
            'start_states="data" for history models.'
        )
    return np.asarray(physics.sample_initial(rng, n), dtype=np.float64)


def _data_states(
    transitions: Any, n: int, rng: np.random.Generator, history: int | None
) -> np.ndarray:
    if transitions is None:
        raise ValueError(
            'start-state protocol "data" draws from the batch data; pass transitions=... '
            "(the Transitions the world model was fitted on)."
        )
    history = int(getattr(transitions, "history", 0) or 0) if history is None else int(history)
    pool = transitions.history_windows(history) if history > 0 else transitions.states
    pool = np.asarray(pool, dtype=np.float64)
    if len(pool) == 0:
        raise ValueError("transitions hold no rows to draw start states from.")
    chosen = rng.choice(len(pool), size=n, replace=n > len(pool))
    return pool[chosen]
