"""RecurrentWorldModel: a history-based world model for the Industrial Benchmark.

The IB is partially observable: fatigue f and consumption c depend on hidden state that
only the recent past reveals. Following the paper, the model predicts f(t+1) and c(t+1)
from the last H = 30 observations and the action, with one recurrent net per variable;
the consumption net sees the history without c ("consumption without c(t), as in the
paper"). Everything else is known exactly: the action moves the steerings v, g, h by
the package's own equations (``apply_action_to_observation``), the set point p is
carried over, and the reward is −c − 3f of the new observation (``ib_reward``).

Each net is a GRU run over the window from the oldest to the newest observation; its
last hidden state, the action and the steerings after the action feed a small ReLU head
that predicts the variable's change from its current value (normalised). The windows
are the model's states: ``(batch, H, 6)`` with index 0 the newest observation, and
``step`` returns the window shifted by one step with the new observation at index 0.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import torch
from torch import nn

from gprl.envs.industrial_benchmark import IB_OBSERVATION_NAMES, apply_action_to_observation, ib_reward
from gprl.exceptions import NotFittedError
from gprl.limits import check_limit
from gprl.models.base import StepResult, data_spaces, set_data_spaces
from gprl.models.serialization import read_model, save_model, saved_parameters
from gprl.models.training import (
    ERROR_COLUMNS,
    TrainingSettings,
    limited_threads,
    moments,
    prediction_error_record,
    train_with_early_stopping,
    training_splits,
)

if TYPE_CHECKING:
    from gprl.data import Transitions

logger = logging.getLogger(__name__)

PREDICTED = ("f", "c")  # fatigue and consumption; the other observations are known exactly
STEERINGS = ("v", "g", "h")
HISTORY_FEATURES = {"f": IB_OBSERVATION_NAMES, "c": tuple(name for name in IB_OBSERVATION_NAMES if name != "c")}


class SequencePredictor(nn.Module):
    """GRU over an observation window plus a ReLU head on (last hidden state, context)."""

    def __init__(self, n_features: int, n_context: int, hidden_size: int, head_size: int) -> None:
        super().__init__()
        self.gru = nn.GRU(n_features, hidden_size, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(hidden_size + n_context, head_size), nn.ReLU(), nn.Linear(head_size, 1)
        )

    def forward(self, sequence: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """Predict ``(batch,)`` from ``sequence`` ``(batch, H, n_features)`` (oldest first) and ``context``."""
        _, last = self.gru(sequence)
        return self.head(torch.cat([last[-1], context], dim=1)).squeeze(1)


class RecurrentWorldModel:
    """GRU world model of the Industrial Benchmark on windows of the last ``history`` observations.

    Args:
        history: window length H (30 in the paper); the model's states are ``(batch, H, 6)``.
        hidden_size: GRU units of each net. On 100,000 IB transitions 16 units were as
            accurate as 32 (f: relative RMSE 0.165 vs 0.168; c: 0.023 vs 0.022) at about a
            third of the step cost, which policy search pays on every rollout step.
        head_size: ReLU units of the head after the GRU.
        max_epochs, batch_size, learning_rate, patience: Adam with early stopping per net
            (f and c each keep their best-validation weights).
        seed: seeds initialisation, minibatch order and the split.
        device: torch device of the weights and the returned tensors.
        chunk_size: rows per chunk in ``step`` (bounds the GRU's working memory).
        progress: show a progress bar over the training epochs; None: when a person watches
            (a terminal or a notebook), see :mod:`gprl.progress`.

    Attributes (after ``fit``):
        generalisation_errors_: one row each for ``f`` and ``c``: one-step RMSE on the
            generalisation set, the std of the next value (``relative_rmse``) and of its
            change (``relative_delta_rmse``).
    """

    registry_name = "recurrent"

    def __init__(
        self,
        *,
        history: int = 30,
        hidden_size: int = 16,
        head_size: int = 16,
        max_epochs: int = 100,
        batch_size: int = 256,
        learning_rate: float = 3e-3,
        patience: int = 10,
        seed: int | None = 0,
        device: str | torch.device = "cpu",
        chunk_size: int = 16_384,
        progress: bool | None = None,
    ) -> None:
        self.history = history
        self.hidden_size = hidden_size
        self.head_size = head_size
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.patience = patience
        self.seed = seed
        self.device = torch.device(device)
        self.chunk_size = chunk_size
        self.progress = progress

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        transitions: Transitions,
        validation: Transitions | None = None,
        generalisation: Transitions | None = None,
    ) -> RecurrentWorldModel:
        """Train on Industrial Benchmark transitions; returns ``self``.

        Splits 80/10/10 by episodes when ``validation`` is not given, like
        :meth:`MLPWorldModel.fit <gprl.models.mlp.MLPWorldModel.fit>`.
        """
        self._check_parameters()
        train, validation, generalisation = training_splits(transitions, validation, generalisation, self.seed)
        self._set_spaces(train)
        rng = np.random.default_rng(self.seed)
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        states = train.states
        self.observation_mean_, self.observation_std_ = moments(states)
        _, self.change_std_ = moments(train.next_states[:, self._predicted] - states[:, self._predicted])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(rng.integers(2**62)))
            self.nets_ = nn.ModuleList(
                SequencePredictor(len(HISTORY_FEATURES[name]), 6, self.hidden_size, self.head_size)
                for name in PREDICTED
            ).to(self.device)
        self._build_buffers()
        self.training_history_ = self._train(train, validation, generator)
        with limited_threads(1):  # small evaluation batches; see limited_threads
            self.generalisation_errors_ = self.evaluate_errors(generalisation)
        logger.info("recurrent world model generalisation errors:\n%s", self.generalisation_errors_.to_string())
        return self

    def _training_settings(self, description: str) -> TrainingSettings:
        return TrainingSettings(
            max_epochs=self.max_epochs, batch_size=self.batch_size,
            learning_rate=self.learning_rate, patience=self.patience,
            progress=self.progress, description=description,
        )

    def _train(self, train: Transitions, validation: Transitions, generator: torch.Generator) -> pd.DataFrame:
        """One-step training: each window's next f and c (the paper's model, trained as usual)."""
        train_inputs = self._training_tensors(train)
        validation_inputs = self._training_tensors(validation)

        def losses(tensors: tuple[torch.Tensor, ...]) -> torch.Tensor:
            windows, actions, targets = tensors
            predicted = self._predict_changes(windows, actions)
            return (predicted - targets).square().mean(0)

        return train_with_early_stopping(
            list(self.nets_.parameters()),
            [list(net.parameters()) for net in self.nets_],
            lambda indices: losses(tuple(tensor[indices] for tensor in train_inputs)),
            lambda: mean_over_parts(losses, validation_inputs),
            len(train_inputs[0]),
            self._training_settings("recurrent"),
            generator=generator,
            group_names=list(PREDICTED),
        )

    def _check_parameters(self) -> None:
        for name in ("history", "hidden_size", "head_size", "chunk_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")
        check_limit("history", int(self.history), "history")  # every start state holds a window

    def _set_spaces(self, transitions: Transitions) -> None:
        names = tuple(transitions.state_names)
        if set(names) != set(IB_OBSERVATION_NAMES):
            raise ValueError(
                f"RecurrentWorldModel models the Industrial Benchmark and needs the observations "
                f"{IB_OBSERVATION_NAMES}, got state names {names}; use MLPWorldModel for other data."
            )
        if len(transitions.action_names) != 3:
            raise ValueError(f"the Industrial Benchmark has 3 actions (Δv, Δg, Δh), got {transitions.action_names}.")
        set_data_spaces(self, transitions)

    @property
    def _predicted(self) -> list[int]:
        return [self.state_names.index(name) for name in PREDICTED]

    def _build_buffers(self) -> None:
        """Index and normalisation tensors used in every forward pass."""
        options = {"dtype": torch.float32, "device": self.device}
        self._mean = torch.as_tensor(self.observation_mean_, **options)
        self._std = torch.as_tensor(self.observation_std_, **options)
        self._change_std = torch.as_tensor(self.change_std_, **options)
        self._features = [
            torch.tensor([self.state_names.index(feature) for feature in HISTORY_FEATURES[name]], device=self.device)
            for name in PREDICTED
        ]
        self._steerings = torch.tensor([self.state_names.index(name) for name in STEERINGS], device=self.device)
        self._predicted_index = torch.tensor(self._predicted, device=self.device)
        self._canonical = torch.tensor(
            [self.state_names.index(name) for name in IB_OBSERVATION_NAMES], device=self.device
        )
        self._from_canonical = torch.argsort(self._canonical)
        self._action_low = torch.tensor(self.action_low, **options)
        self._action_high = torch.tensor(self.action_high, **options)

    def _training_tensors(self, transitions: Transitions) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Windows, actions and normalised changes of f and c as float32 tensors."""
        windows = transitions.history_windows(self.history)
        changes = transitions.next_states[:, self._predicted] - transitions.states[:, self._predicted]
        options = {"dtype": torch.float32, "device": self.device}
        return (
            torch.as_tensor(windows, **options),
            torch.as_tensor(transitions.actions, **options),
            torch.as_tensor(changes / self.change_std_, **options),
        )

    def _predict_changes(self, windows: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Normalised predicted changes of (f, c), ``(batch, 2)``, for windows (newest first)."""
        current = windows[:, 0]
        after_action = self._apply_action(current, actions)
        sequence = ((windows.flip(1) - self._mean) / self._std)
        context = torch.cat(
            [actions, ((after_action - self._mean) / self._std).index_select(1, self._steerings)], dim=1
        )
        return torch.stack(
            [net(sequence.index_select(2, features), context) for net, features in zip(self.nets_, self._features)],
            dim=1,
        )

    def _apply_action(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``apply_action_to_observation`` in this model's column order."""
        canonical = observations.index_select(1, self._canonical)
        return apply_action_to_observation(canonical, actions).index_select(1, self._from_canonical)

    # ---------------------------------------------------------------- inference
    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Advance windows ``(batch, H, 6)`` (index 0 newest) under actions ``(batch, 3)``.

        Returns the shifted windows with the new observation at index 0 (v, g, h moved by
        the action exactly, p carried, f and c predicted), rewards −c − 3f and all-False
        terminals (the IB never ends).
        """
        self._check_fitted("step")
        windows, actions = self._check_batch(states, actions)
        next_windows = torch.empty_like(windows)
        with torch.no_grad():
            actions = torch.maximum(torch.minimum(actions, self._action_high), self._action_low)
            for start in range(0, len(windows), self.chunk_size):
                stop = min(start + self.chunk_size, len(windows))
                chunk, chunk_actions = windows[start:stop], actions[start:stop]
                new = self._apply_action(chunk[:, 0], chunk_actions)
                changes = self._predict_changes(chunk, chunk_actions) * self._change_std
                new[:, self._predicted_index] = chunk[:, 0].index_select(1, self._predicted_index) + changes
                next_windows[start:stop, 0] = new
            next_windows[:, 1:] = windows[:, :-1]
            newest = next_windows[:, 0].index_select(1, self._canonical)
            rewards = ib_reward(newest)
        terminals = torch.zeros(len(windows), dtype=torch.bool, device=self.device)
        return StepResult(next_windows, rewards, terminals)

    def next_observations(self, windows: Any, actions: Any) -> torch.Tensor:
        """The predicted next observation ``(batch, 6)`` after each window ``(batch, H, 6)`` and action."""
        return self.step(windows, actions).next_states[:, 0]

    def _check_batch(self, states: Any, actions: Any) -> tuple[torch.Tensor, torch.Tensor]:
        windows = torch.as_tensor(states, device=self.device).to(torch.float32)
        actions = torch.as_tensor(actions, device=self.device).to(torch.float32)
        expected = (self.history, len(self.state_names))
        if windows.ndim != 3 or tuple(windows.shape[1:]) != expected:
            raise ValueError(
                f"states must be observation windows of shape (batch, {expected[0]}, {expected[1]}) "
                f"(index 0 newest), got {tuple(windows.shape)}."
            )
        if actions.shape != (windows.shape[0], len(self.action_names)):
            raise ValueError(
                f"actions must have shape ({windows.shape[0]}, {len(self.action_names)}), got {tuple(actions.shape)}."
            )
        return windows, actions

    def _check_fitted(self, call: str) -> None:
        if not hasattr(self, "nets_"):
            raise NotFittedError(f"this RecurrentWorldModel is not fitted yet; call fit(transitions) before {call}().")

    def evaluate_errors(self, transitions: Transitions) -> pd.DataFrame:
        """One-step errors of f and c on ``transitions`` (see ``generalisation_errors_``)."""
        self._check_fitted("evaluate_errors")
        windows = transitions.history_windows(self.history)
        predicted = np.concatenate([
            self.next_observations(windows[start : start + 8192], transitions.actions[start : start + 8192])
            .double().cpu().numpy()
            for start in range(0, len(windows), 8192)
        ])
        states, next_states = transitions.states, transitions.next_states
        records = [
            prediction_error_record(
                name, predicted[:, index], next_states[:, index], next_states[:, index] - states[:, index]
            )
            for name, index in zip(PREDICTED, self._predicted)
        ]
        return pd.DataFrame.from_records(records, columns=ERROR_COLUMNS)

    # ------------------------------------------------------------ persistence
    def save(self, directory: str | Path) -> Path:
        """Write ``weights.pt`` (tensors only) and ``model.json`` into ``directory``."""
        self._check_fitted("save")
        tensors = {f"nets.{name}": value for name, value in self.nets_.state_dict().items()}
        tensors["observation_mean"] = torch.as_tensor(self.observation_mean_)
        tensors["observation_std"] = torch.as_tensor(self.observation_std_)
        tensors["change_std"] = torch.as_tensor(self.change_std_)
        metadata = {
            "parameters": self.get_params(),
            **data_spaces(self),
            "generalisation_errors": self.generalisation_errors_,
        }
        return save_model(directory, self.registry_name, metadata, tensors)

    @classmethod
    def load(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> RecurrentWorldModel:
        """Rebuild a model written by :meth:`save` (weights-only ``torch.load``)."""
        metadata, tensors = read_model(directory, cls.registry_name)
        model = cls(**{**saved_parameters(metadata, cls, directory), "device": device})
        model._check_parameters()
        set_data_spaces(model, metadata)
        model.observation_mean_ = tensors["observation_mean"].numpy()
        model.observation_std_ = tensors["observation_std"].numpy()
        model.change_std_ = tensors["change_std"].numpy()
        _check_stored_sizes(tensors, model.hidden_size, model.head_size)
        model.nets_ = nn.ModuleList(
            SequencePredictor(len(HISTORY_FEATURES[name]), 6, model.hidden_size, model.head_size) for name in PREDICTED
        )
        prefix = "nets."
        model.nets_.load_state_dict(
            {name[len(prefix) :]: value for name, value in tensors.items() if name.startswith(prefix)}
        )
        model.nets_.to(model.device)
        model._build_buffers()
        model.generalisation_errors_ = pd.DataFrame.from_records(
            metadata.get("generalisation_errors", []), columns=ERROR_COLUMNS
        )
        return model

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters (JSON-ready; ``device`` is chosen again on load)."""
        return {
            "history": self.history, "hidden_size": self.hidden_size, "head_size": self.head_size,
            "max_epochs": self.max_epochs, "batch_size": self.batch_size,
            "learning_rate": self.learning_rate, "patience": self.patience, "seed": self.seed,
            "chunk_size": self.chunk_size, "progress": self.progress,
        }

    def __repr__(self) -> str:
        return f"RecurrentWorldModel(history={self.history}, hidden_size={self.hidden_size}, seed={self.seed})"


def mean_over_parts(losses: Any, tensors: tuple[torch.Tensor, ...], size: int = 8192) -> torch.Tensor:
    """Mean per-net loss over all rows, evaluated in blocks of ``size`` rows to bound memory."""
    n_rows = len(tensors[0])
    total = torch.zeros(len(PREDICTED), device=tensors[0].device)
    for start in range(0, n_rows, size):
        part = tuple(tensor[start : start + size] for tensor in tensors)
        total += losses(part) * len(part[0])
    return total / n_rows


def _check_stored_sizes(tensors: dict[str, torch.Tensor], hidden_size: int, head_size: int) -> None:
    """Refuse a model.json whose net sizes are not the stored weights' before the nets are built:
    a few bytes of JSON could otherwise ask for a 10^9-unit GRU."""
    for net in range(len(PREDICTED)):
        for name, expected in ((f"nets.{net}.gru.weight_hh_l0", (3 * hidden_size, hidden_size)),
                               (f"nets.{net}.head.2.weight", (1, head_size))):
            stored = tensors.get(name)
            if stored is None or tuple(stored.shape) != expected:
                found = "no such tensor" if stored is None else f"shape {tuple(stored.shape)}"
                raise ValueError(f"weights.pt's {name} has {found}, expected {expected} from the saved "
                                 f"hidden_size {hidden_size} and head_size {head_size}; the model files do not "
                                 "belong together.")
