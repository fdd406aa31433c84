"""How well a world model predicts the *change* of a state, and a model that predicts none.

Judging the predicted next state against the spread of next states flatters a model: a
state variable that moves little per step (a position, the IB's fatigue) is predicted
"well" by ``next = current``. Model-quality tests therefore score the predicted change
``s' - s`` against the true change, relative to the true change's standard deviation:

    relative change RMSE = RMSE(predicted change - true change) / std(true change)

A model that predicts no change scores ``sqrt(1 + mean² / std²) >= 1``, and so does any
constant change, so every threshold below 1 rejects them. :class:`NoChangeModel` is that
model, for the tests that prove each quality check does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from gprl.models.base import StepResult
from gprl.models.mlp import absorbed_rows


def relative_change_rmse(predicted_next: np.ndarray, states: np.ndarray, next_states: np.ndarray) -> np.ndarray:
    """Per column: RMSE of the predicted change against the true one, over the true change's std."""
    true_change = next_states - states
    error = (predicted_next - states) - true_change
    return np.sqrt(np.mean(error**2, axis=0)) / np.std(true_change, axis=0)


def markov_change_scores(model: Any, transitions: Any) -> dict[str, float]:
    """Relative change RMSE of each state variable of a Markov model on ``transitions``.

    Rows whose state is already absorbing are left out: the models do not learn to freeze
    them (policy search does), so their "change" is not the model's to predict.
    """
    keep = ~absorbed_rows(transitions)
    states, next_states = transitions.states[keep], transitions.next_states[keep]
    predicted = model.step(torch.as_tensor(states), torch.as_tensor(transitions.actions[keep])).next_states
    scores = relative_change_rmse(predicted.double().cpu().numpy(), states, next_states)
    return dict(zip(model.state_names, scores.tolist()))


def window_change_scores(model: Any, transitions: Any, names: tuple[str, ...]) -> dict[str, float]:
    """Relative change RMSE of the newest observation's ``names`` for a history model."""
    windows = torch.as_tensor(transitions.history_windows(model.history), dtype=torch.float32)
    predicted = model.step(windows, torch.as_tensor(transitions.actions, dtype=torch.float32)).next_states[:, 0]
    columns = [list(model.state_names).index(name) for name in names]
    scores = relative_change_rmse(
        predicted.double().cpu().numpy()[:, columns],
        transitions.states[:, columns],
        transitions.next_states[:, columns],
    )
    return dict(zip(names, scores.tolist()))


class NoChangeModel:
    """A world model whose step returns its input state (or window): ``next = current``."""

    def __init__(self, model: Any) -> None:
        self.state_names = model.state_names
        self.action_names = model.action_names
        self.history = getattr(model, "history", 0)

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        states = torch.as_tensor(states, dtype=torch.float32)
        return StepResult(states.clone(), torch.zeros(len(states)), torch.zeros(len(states), dtype=torch.bool))
