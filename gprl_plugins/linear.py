"""LinearWorldModel: an example world-model plugin, a least-squares linear model of state changes.

It shows everything a plugin needs: keyword-only constructor, ``fit`` returning ``self``,
a batched ``step`` on torch tensors, and ``save``/``load`` through tensors and JSON only.
It is registered in ``setup.cfg`` as::

    [options.entry_points]
    gprl.world_models =
        linear = gprl_plugins.linear:LinearWorldModel

Linear dynamics are a useful baseline: the cart-pole is nearly linear near the upright,
the mountain car is not, and the gap to the MLP shows what the nets buy.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch

from gprl import NotFittedError
from gprl.envs import make_physics
from gprl.models import (
    ERROR_COLUMNS,
    StepResult,
    absorbed_rows,
    checked_batch,
    data_spaces,
    prediction_error_record,
    read_model,
    save_model,
    saved_parameters,
    set_data_spaces,
)

if TYPE_CHECKING:
    from gprl import Transitions


class LinearWorldModel:
    """``next_state = state + [state, action, 1] @ coefficients``, fitted by (ridge) least squares.

    Args:
        ridge: L2 penalty on the coefficients (not on the intercept), in units of the
            normalised inputs; a small value keeps the solve well-posed for collinear data.
        seed: seeds the 90/10 split into training and generalisation episodes.
        device: torch device of the coefficients and returned tensors.

    Reward and terminal flag come from the benchmark's known reward function on the
    predicted successor, as for ``MLPWorldModel(reward="known")``; rows whose state is
    already absorbing are left out of the fit.
    """

    history = 0
    registry_name = "linear"

    def __init__(self, *, ridge: float = 1e-6, seed: int | None = 0, device: str | torch.device = "cpu") -> None:
        self.ridge = ridge
        self.seed = seed
        self.device = torch.device(device)

    def fit(self, transitions: Transitions, validation: Transitions | None = None) -> LinearWorldModel:
        """Fit on 90 % of the episodes and report errors on the rest (or on ``validation``)."""
        if not (isinstance(self.ridge, (int, float)) and self.ridge >= 0):
            raise ValueError(f"ridge must be a non-negative number, got {self.ridge!r}.")
        if validation is None:
            transitions, validation = transitions.split((0.9, 0.1), seed=self.seed)
        if transitions.benchmark is None:
            raise ValueError("LinearWorldModel needs data from a gprl benchmark (for its reward function).")
        set_data_spaces(self, transitions)
        keep = ~absorbed_rows(transitions)
        inputs = np.concatenate([transitions.states[keep], transitions.actions[keep]], axis=1)
        deltas = transitions.next_states[keep] - transitions.states[keep]
        if len(inputs) <= inputs.shape[1]:
            raise ValueError(
                f"a linear model of {inputs.shape[1]} inputs needs more than {inputs.shape[1]} "
                f"non-absorbing transitions, got {len(inputs)}."
            )
        self.coefficients_ = _ridge_least_squares(inputs, deltas, float(self.ridge))
        self._build()
        self.generalisation_errors_ = self.evaluate_errors(validation)
        return self

    def _build(self) -> None:
        self.physics_ = make_physics(self.benchmark, **self.env_kwargs)
        self._coefficients = torch.as_tensor(self.coefficients_, dtype=torch.float32, device=self.device)
        self._action_low = torch.tensor(self.action_low, dtype=torch.float32, device=self.device)
        self._action_high = torch.tensor(self.action_high, dtype=torch.float32, device=self.device)

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Advance ``(batch, n_states)`` states under clipped ``(batch, n_actions)`` actions."""
        if not hasattr(self, "coefficients_"):
            raise NotFittedError("this LinearWorldModel is not fitted yet; call fit(transitions) before step().")
        states, actions = checked_batch(self, states, actions, torch.float32)
        with torch.no_grad():
            actions = torch.maximum(torch.minimum(actions, self._action_high), self._action_low)
            n_states = states.shape[1]
            coefficients = self._coefficients
            # intercept + states @ A + actions @ B, without concatenating the inputs
            next_states = torch.addmm(coefficients[-1], states, coefficients[:n_states])
            next_states.addmm_(actions, coefficients[n_states:-1]).add_(states)
            rewards = self.physics_.reward(next_states).to(torch.float32)
            terminals = self.physics_.terminal(next_states).to(torch.bool)
        return StepResult(next_states, rewards, terminals)

    def evaluate_errors(self, transitions: Transitions) -> pd.DataFrame:
        """One-step errors per state variable, in the same table as ``MLPWorldModel``'s."""
        keep = ~absorbed_rows(transitions)
        states, next_states = transitions.states[keep], transitions.next_states[keep]
        predicted = self.step(states, transitions.actions[keep]).next_states.double().cpu().numpy()
        records = [
            prediction_error_record(
                name, predicted[:, index], next_states[:, index], next_states[:, index] - states[:, index]
            )
            for index, name in enumerate(self.state_names)
        ]
        return pd.DataFrame.from_records(records, columns=ERROR_COLUMNS)

    def save(self, directory: str | Path) -> Path:
        """Write ``weights.pt`` (the coefficient tensor) and ``model.json``."""
        if not hasattr(self, "coefficients_"):
            raise NotFittedError("this LinearWorldModel is not fitted yet; call fit(transitions) before save().")
        metadata = {
            "parameters": {"ridge": self.ridge, "seed": self.seed},
            **data_spaces(self),
            "generalisation_errors": self.generalisation_errors_,
        }
        tensors = {"coefficients": torch.as_tensor(self.coefficients_)}
        return save_model(directory, self.registry_name, metadata, tensors)

    @classmethod
    def load(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> LinearWorldModel:
        """Rebuild a model written by :meth:`save`."""
        metadata, tensors = read_model(directory, cls.registry_name)
        model = cls(**saved_parameters(metadata, cls, directory), device=device)
        set_data_spaces(model, metadata)
        model.coefficients_ = tensors["coefficients"].numpy()
        model.generalisation_errors_ = pd.DataFrame.from_records(
            metadata["generalisation_errors"], columns=ERROR_COLUMNS
        )
        model._build()
        return model

    def __repr__(self) -> str:
        return f"LinearWorldModel(ridge={self.ridge})"


def _ridge_least_squares(inputs: np.ndarray, targets: np.ndarray, ridge: float) -> np.ndarray:
    """Coefficients ``(n_inputs + 1, n_targets)``, the intercept last, on standardised inputs."""
    mean = inputs.mean(axis=0)
    std = inputs.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    scaled = (inputs - mean) / std
    design = np.concatenate([scaled, np.ones((len(scaled), 1))], axis=1)
    penalty = ridge * len(scaled) * np.eye(design.shape[1])
    penalty[-1, -1] = 0.0
    solution = np.linalg.solve(design.T @ design + penalty, design.T @ targets)
    weights = solution[:-1] / std[:, None]
    intercept = solution[-1] - mean @ weights
    return np.concatenate([weights, intercept[None, :]], axis=0)
