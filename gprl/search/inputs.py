"""Policy inputs: names and values of what a policy equation reads.

Markov benchmarks hand the policy the state variables themselves. History benchmarks (the
Industrial Benchmark) hand it lagged observations ``{name}_{lag}``, lag-major, which is a
``(n, H, n_states)`` window reshaped to ``(n, H * n_states)``; their inputs are normalised
with the training data's mean and standard deviation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gprl.expressions import lagged_variable_names


def policy_variables(state_names: Sequence[str], history: int) -> tuple[str, ...]:
    """Input names of a policy over ``state_names`` with ``history`` lags (0: the states)."""
    return lagged_variable_names(tuple(state_names), int(history))


def policy_inputs(
    observations: np.ndarray,
    normalization: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Flatten states ``(n, d)`` or windows ``(n, H, d)`` into policy inputs ``(n, H*d)``.

    ``normalization`` is ``(mean, std)`` per state variable, applied at every lag.
    """
    observations = np.asarray(observations, dtype=np.float64)
    if observations.ndim not in (2, 3):
        raise ValueError(
            f"observations must be states (n, d) or windows (n, H, d), got shape {observations.shape}."
        )
    if normalization is not None:
        mean, std = (np.asarray(part, dtype=np.float64) for part in normalization)
        observations = (observations - mean) / std
    return observations.reshape(len(observations), -1)
