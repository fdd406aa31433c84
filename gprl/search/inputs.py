"""Policy inputs: names and values of what a policy equation reads.

Markov benchmarks hand the policy the state variables themselves. History benchmarks (the
Industrial Benchmark) hand it lagged observations ``{name}_{lag}``, lag-major, which is a
``(n, H, n_states)`` window reshaped to ``(n, H * n_states)``; their inputs are normalised
with the training data's mean and standard deviation.

:func:`policy_inputs` builds them from numpy observations at the edges (evaluation,
export); :class:`InputColumns` picks them out of the world model's state tensors inside
model rollouts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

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


class InputColumns:
    """The policy inputs inside a model rollout: columns of the model's states, normalised.

    It also stands in for the primitive set when trees are compiled
    (:func:`gprl.search.interpreter.compile_population` reads ``variable_names`` and
    ``primitives``), so the trees' variables are the columns in ``input_names`` order.

    Args:
        primitive_set: supplies ``primitives``.
        input_names: policy variable names in column order; each is a model state name
            (lag 0) or ``"<state>_<lag>"`` for history models.
        state_names: the model's state variables.
        history: the model's window length (0: Markov states).
        normalization: ``(mean, std)`` per model state variable, or None.

    Raises:
        ValueError: a name that is no model state (nor a lag of one), or a normalisation
            without one mean and one positive std per state variable.
    """

    def __init__(
        self,
        primitive_set: Any,
        input_names: Sequence[str],
        *,
        state_names: Sequence[str],
        history: int,
        normalization: Any,
        dtype: torch.dtype,
        device: torch.device,
    ) -> None:
        self.variable_names = tuple(input_names)
        self.primitives: Mapping[str, Any] = primitive_set.primitives
        self.state_names = tuple(state_names)
        self.history = history
        self.dtype = dtype
        self.device = device
        self.columns = self._columns_of(self.variable_names)
        self.normalization = self._check_normalization(normalization)
        self._table: tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None = None
        # The common Markov case reads every state as it is: no gather, no arithmetic.
        self.are_states = self.normalization is None and self.columns.tolist() == list(
            range(len(self.state_names) * max(self.history, 1))
        )

    def __call__(self, states: torch.Tensor) -> torch.Tensor:
        """Policy inputs ``(individuals, rows, n_inputs)`` from states or windows."""
        flat = states.reshape(states.shape[0], states.shape[1], -1)
        if self.are_states:  # the window (or state) itself; a model's own numbers after it are not inputs
            return flat if flat.shape[2] == len(self.columns) else flat[:, :, : len(self.columns)]
        inputs = flat.index_select(2, self.columns)
        if self.normalization is not None:
            mean, std = self.normalization
            inputs = (inputs - mean) / std
        return inputs

    def column_table(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Per policy input: its flat column of a state, and its mean and std (float32; None
        without normalisation), for a compiled kernel that builds the inputs it needs only."""
        if self._table is None:
            source = self.columns.cpu().numpy().astype(np.int64)
            if self.normalization is None:
                self._table = (source, None, None)
            else:
                mean, std = (part.cpu().numpy().astype(np.float32) for part in self.normalization)
                self._table = (source, mean, std)
        return self._table

    def _columns_of(self, names: Sequence[str]) -> torch.Tensor:
        """Flat index into a state (``var``) or window (``lag * n_states + var``) per input name."""
        n_states = len(self.state_names)
        lags = max(self.history, 1)
        columns = []
        for name in names:
            if name in self.state_names:
                columns.append(self.state_names.index(name))
                continue
            base, _, lag = name.rpartition("_")
            if base in self.state_names and lag.isdigit() and int(lag) < lags:
                columns.append(int(lag) * n_states + self.state_names.index(base))
                continue
            raise ValueError(
                f"policy input {name!r} is not a model state ({', '.join(self.state_names)})"
                + (f" nor '<state>_<lag>' with lag < {lags}" if self.history else "")
                + "; rename the primitive set's variables or pass input_names."
            )
        return torch.as_tensor(columns, dtype=torch.long, device=self.device)

    def _check_normalization(self, normalization: Any) -> tuple[torch.Tensor, torch.Tensor] | None:
        if normalization is None:
            return None
        try:
            mean, std = (np.asarray(part, dtype=np.float64).reshape(-1) for part in normalization)
        except (TypeError, ValueError):
            raise ValueError(
                f"normalization must be a (mean, std) pair of arrays, got {type(normalization).__name__}."
            ) from None
        n_states = len(self.state_names)
        if mean.shape != (n_states,) or std.shape != (n_states,) or not (std > 0).all():
            raise ValueError(
                f"normalization needs one mean and one positive std per state variable ({n_states}), "
                f"got mean shape {mean.shape} and std {std.tolist()}."
            )
        variables = (self.columns % n_states).cpu().numpy()
        return (
            torch.as_tensor(mean[variables], dtype=self.dtype, device=self.device),
            torch.as_tensor(std[variables], dtype=self.dtype, device=self.device),
        )
