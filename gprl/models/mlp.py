"""MLPWorldModel: one small MLP per state variable predicting that variable's change.

This is the paper's world model (Hein et al. 2018): for each state variable an MLP with
three hidden layers of ten ReLU units maps the normalised (state, action) to the
normalised change of that variable; the successor state is state + change. Rewards and
terminal flags come from the benchmark's known reward function applied to the predicted
successor (the paper's setting), or from a second, learned net.

The nets are trained together (one stacked autograd module) with early stopping per
variable on a validation set, and evaluated by a fused feature-major kernel
(:mod:`gprl.models.fused`) because policy search steps the model ~10^5 times per
generation on up to a million rows. Saving and loading live in
:mod:`gprl.models.mlp_persistence`.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F

from gprl.exceptions import NotFittedError, UnknownNameError
from gprl.models.base import StepResult, checked_batch, set_data_spaces
from gprl.models.fused import BACKENDS, FusedMLPKernel, StackedMLPs
from gprl.models.mlp_persistence import load_mlp_model, save_mlp_model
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
    from gprl.envs.physics import Physics

logger = logging.getLogger(__name__)

REWARD_SOURCES = ("known", "learned")


class MLPWorldModel:
    """The paper's world model: per-variable MLPs on (state, action) predicting state changes.

    Args:
        hidden_sizes: units of each hidden layer of every per-variable net (ReLU).
        reward: ``"known"`` computes reward and terminal flag with the benchmark's reward
            function on the predicted successor (``gprl.envs.make_physics(transitions.benchmark,
            **transitions.env_kwargs)``); the data must name a benchmark with physics.
            ``"learned"`` trains a second pair of nets on the next state (the reward of
            *arriving* somewhere, as in the ``Physics`` protocol): a regression for the
            reward and a logistic classifier for the terminal flag (``terminal = logit >
            0``); use it for data without a known reward function. Both are trained on all
            rows, including absorbed ones (their reward is the absorbing reward).
        max_epochs, batch_size, learning_rate, patience: Adam training with early stopping;
            each variable's net keeps its weights from its best validation epoch, and
            training stops once no net has improved for ``patience`` epochs.
        seed: seeds the weight initialisation, minibatch order and the data split.
        device: torch device of the weights and of the returned tensors.
        chunk_size: rows per chunk of the torch inference kernel (16,384 measured best on a
            2-core CPU: activations stay in cache).
        kernel_backend: ``"auto"`` (the compiled numba kernel on the CPU when numba is
            installed, else torch), ``"compiled"`` or ``"torch"``; see
            :class:`~gprl.models.fused.FusedMLPKernel`. The backends agree to float32 rounding.
        progress: show a progress bar over the training epochs; None: when a person watches
            (a terminal or a notebook), see :mod:`gprl.progress`.

    Absorbing states: the model does not learn to freeze terminal states (policy search
    freezes rollouts itself once they are terminal), so training ignores transitions whose
    state is already absorbing, recognised as rows with ``terminal`` set and
    ``next_state == state``.

    Attributes (after ``fit``):
        generalisation_errors_: DataFrame with one row per state variable (and ``reward``
            when learned): ``rmse`` of the one-step prediction of the next state on the
            generalisation set, ``std`` of that next-state variable there,
            ``relative_rmse = rmse / std``, and ``delta_std`` / ``relative_delta_rmse``
            against the std of the variable's *change* (the harder yardstick: predicting "no
            change" scores 1 there but near 0 against ``std`` for slow variables).
        training_history_: per-epoch, per-net losses (see ``train_with_early_stopping``).
        kernel_backend_: the inference kernel in use, ``"compiled"`` or ``"torch"``.
    """

    history = 0
    registry_name = "mlp"

    def __init__(
        self,
        *,
        hidden_sizes: Sequence[int] = (10, 10, 10),
        reward: str = "known",
        max_epochs: int = 300,
        batch_size: int = 128,
        learning_rate: float = 3e-3,
        patience: int = 30,
        seed: int | None = 0,
        device: str | torch.device = "cpu",
        chunk_size: int = 16_384,
        kernel_backend: str = "auto",
        progress: bool | None = None,
    ) -> None:
        self.hidden_sizes = tuple(hidden_sizes)
        self.reward = reward
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.patience = patience
        self.seed = seed
        self.device = torch.device(device)
        self.chunk_size = chunk_size
        self.kernel_backend = kernel_backend
        self.progress = progress

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        transitions: Transitions,
        validation: Transitions | None = None,
        generalisation: Transitions | None = None,
    ) -> MLPWorldModel:
        """Train on ``transitions``; returns ``self``.

        Without ``validation`` the data is split 80/10/10 by whole episodes
        (``transitions.split(seed=seed)``) into training, validation (early stopping) and
        generalisation (``generalisation_errors_``) sets. With ``validation`` all of
        ``transitions`` is used for training, and the errors are reported on
        ``generalisation`` if given, else on ``validation``.
        """
        self._check_parameters()
        train, validation, generalisation = training_splits(transitions, validation, generalisation, self.seed)
        set_data_spaces(self, train)
        rng = np.random.default_rng(self.seed)
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))

        self.physics_ = self._physics(train) if self.reward == "known" else None
        self.dynamics_ = StackedMLPs(
            len(self.state_names) + len(self.action_names), len(self.state_names),
            self.hidden_sizes, generator=generator, device=self.device,
        )
        inputs, deltas = _dynamics_arrays(train)
        self.input_mean_, self.input_std_ = moments(inputs)
        self.delta_mean_, self.delta_std_ = moments(deltas)
        validation_inputs, validation_deltas = _dynamics_arrays(validation)
        if len(inputs) == 0 or len(validation_inputs) == 0:
            raise ValueError(
                f"training needs non-absorbing transitions in both sets; got {len(inputs)} for "
                f"training and {len(validation_inputs)} for validation. Collect more data."
            )
        histories = [
            self._train_stack(
                self.dynamics_,
                self._normalise(inputs, self.input_mean_, self.input_std_),
                self._normalise(deltas, self.delta_mean_, self.delta_std_),
                self._normalise(validation_inputs, self.input_mean_, self.input_std_),
                self._normalise(validation_deltas, self.delta_mean_, self.delta_std_),
                generator, names=self.state_names, description="dynamics",
            )
        ]
        if self.reward == "learned":
            histories.append(self._fit_outcome(train, validation, generator))
        self.training_history_ = pd.concat(histories, ignore_index=True)
        self._build_kernels()
        with limited_threads(1):  # small evaluation batches; see limited_threads
            self.generalisation_errors_ = self.evaluate_errors(generalisation)
        logger.info("MLP world model generalisation errors:\n%s", self.generalisation_errors_.to_string())
        return self

    def _check_parameters(self) -> None:
        if self.reward not in REWARD_SOURCES:
            raise ValueError(f"reward must be one of {list(REWARD_SOURCES)}, got {self.reward!r}.")
        if any(
            isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1
            for size in self.hidden_sizes
        ):
            raise ValueError(f"hidden_sizes must be positive integers, got {self.hidden_sizes!r}.")
        if isinstance(self.chunk_size, bool) or not isinstance(self.chunk_size, int) or self.chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {self.chunk_size!r}.")
        if self.kernel_backend not in BACKENDS:
            raise ValueError(
                f"kernel_backend must be one of {list(BACKENDS)}, got {self.kernel_backend!r}."
            )
        self._settings("check")

    def _settings(self, description: str) -> TrainingSettings:
        return TrainingSettings(
            max_epochs=self.max_epochs, batch_size=self.batch_size,
            learning_rate=self.learning_rate, patience=self.patience,
            progress=self.progress, description=description,
        )

    def _physics(self, transitions: Transitions) -> Physics:
        from gprl.envs import make_physics

        if transitions.benchmark is None:
            raise ValueError(
                "reward='known' needs the benchmark's reward function, but the data name no benchmark; "
                "learn the reward from the data with reward='learned' (gprl fit --reward learned), or name the "
                "benchmark the data come from (Transitions.load(..., benchmark=...), gprl fit --benchmark NAME)."
            )
        try:
            return make_physics(transitions.benchmark, **transitions.env_kwargs)
        except UnknownNameError as error:
            raise ValueError(
                f"reward='known' needs a benchmark with physics, but {transitions.benchmark!r} has "
                f"none ({error}); learn the reward from the data with reward='learned' (gprl fit --reward learned)."
            ) from error

    def _normalise(self, values: np.ndarray, mean: np.ndarray, std: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((values - mean) / std, dtype=torch.float32, device=self.device)

    def _train_stack(
        self,
        stack: StackedMLPs,
        inputs: torch.Tensor,
        targets: torch.Tensor,
        validation_inputs: torch.Tensor,
        validation_targets: torch.Tensor,
        generator: torch.Generator,
        *,
        names: Sequence[str],
        description: str,
        logistic: Sequence[bool] | None = None,
    ) -> pd.DataFrame:
        """Train every net of ``stack``; nets flagged in ``logistic`` get a logistic loss."""
        logistic_mask = torch.tensor(logistic or [False] * stack.n_nets, device=self.device)

        def losses(outputs: torch.Tensor, wanted: torch.Tensor) -> torch.Tensor:
            squared = (outputs - wanted).square().mean(0)
            if not bool(logistic_mask.any()):
                return squared
            cross_entropy = F.binary_cross_entropy_with_logits(outputs, wanted, reduction="none").mean(0)
            return torch.where(logistic_mask, cross_entropy, squared)

        return train_with_early_stopping(
            list(stack.parameters()),
            [stack.net_parameters(net) for net in range(stack.n_nets)],
            lambda indices: losses(stack(inputs[indices]), targets[indices]),
            lambda: losses(stack(validation_inputs), validation_targets),
            len(inputs),
            self._settings(description),
            generator=generator,
            group_names=[f"{description}:{name}" for name in names],
        )

    def _fit_outcome(self, train: Transitions, validation: Transitions, generator: torch.Generator) -> pd.DataFrame:
        """Train the learned reward regression and terminal classifier on the next state."""
        inputs, targets = _outcome_arrays(train)
        validation_inputs, validation_targets = _outcome_arrays(validation)
        self.outcome_input_mean_, self.outcome_input_std_ = moments(inputs)
        reward_mean, reward_std = moments(targets[:, :1])
        self.outcome_mean_ = np.array([reward_mean[0], 0.0])
        self.outcome_std_ = np.array([reward_std[0], 1.0])
        self.outcome_ = StackedMLPs(
            inputs.shape[1], 2, self.hidden_sizes, generator=generator, device=self.device
        )
        return self._train_stack(
            self.outcome_,
            self._normalise(inputs, self.outcome_input_mean_, self.outcome_input_std_),
            self._normalise(targets, self.outcome_mean_, self.outcome_std_),
            self._normalise(validation_inputs, self.outcome_input_mean_, self.outcome_input_std_),
            self._normalise(validation_targets, self.outcome_mean_, self.outcome_std_),
            generator, names=("reward", "terminal"), description="outcome", logistic=(False, True),
        )

    def _build_kernels(self) -> None:
        n_states = len(self.state_names)
        self._kernel = FusedMLPKernel(
            list(self.dynamics_.weights), list(self.dynamics_.biases),
            input_shift=self.input_mean_, input_scale=self.input_std_,
            output_shift=self.delta_mean_, output_scale=self.delta_std_,
            input_low=[-np.inf] * n_states + list(self.action_low),
            input_high=[np.inf] * n_states + list(self.action_high),
            chunk_size=self.chunk_size, device=self.device, backend=self.kernel_backend,
        )
        self._outcome_kernel = None
        if self.reward == "learned":
            self._outcome_kernel = FusedMLPKernel(
                list(self.outcome_.weights), list(self.outcome_.biases),
                input_shift=self.outcome_input_mean_, input_scale=self.outcome_input_std_,
                output_shift=self.outcome_mean_, output_scale=self.outcome_std_,
                chunk_size=self.chunk_size, device=self.device, backend=self.kernel_backend,
            )
        self.kernel_backend_ = self._kernel.backend

    def with_kernel_backend(self, backend: str) -> MLPWorldModel:
        """A copy that shares the trained nets but steps with another kernel backend.

        For benchmarks and for checking one backend against the other on the same model.
        """
        self._check_fitted("with_kernel_backend")
        twin = copy.copy(self)
        twin.kernel_backend = backend
        twin._check_parameters()
        twin._build_kernels()
        return twin

    # ---------------------------------------------------------------- inference
    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Advance ``(batch, n_states)`` states under ``(batch, n_actions)`` actions by one step.

        Actions are clipped to the action bounds first, as the real system does. Returns
        float32 next states, float32 rewards ``(batch,)`` and bool terminals ``(batch,)``.
        """
        self._check_fitted("step")
        states, actions = checked_batch(self, states, actions, torch.float32)
        with torch.no_grad():
            next_states = self._kernel([states, actions], residual=states)  # clips the actions
            if self._outcome_kernel is None:
                rewards, terminals = known_outcome(self.physics_, next_states)
            else:
                outcome = self._outcome_kernel([next_states])
                rewards, terminals = outcome[:, 0].contiguous(), outcome[:, 1] > 0.0
        return StepResult(next_states, rewards, terminals)

    def _check_fitted(self, call: str) -> None:
        if not hasattr(self, "dynamics_"):
            raise NotFittedError(f"this MLPWorldModel is not fitted yet; call fit(transitions) before {call}().")

    @property
    def flops_per_row(self) -> int:
        """Floating-point operations per row and step of the nets' weights (2 per weight)."""
        self._check_fitted("flops_per_row")
        flops = self._kernel.flops_per_row
        return flops + (self._outcome_kernel.flops_per_row if self._outcome_kernel is not None else 0)

    def per_variable_modules(self) -> list[torch.nn.Sequential]:
        """The dynamics nets as separate ``nn.Sequential`` modules on normalised inputs/outputs."""
        self._check_fitted("per_variable_modules")
        return self.dynamics_.to_modules()

    def evaluate_errors(self, transitions: Transitions) -> pd.DataFrame:
        """One-step prediction errors on ``transitions`` (see ``generalisation_errors_``)."""
        self._check_fitted("evaluate_errors")
        inputs, deltas = _dynamics_arrays(transitions)
        n_states = len(self.state_names)
        states, actions = inputs[:, :n_states], inputs[:, n_states:]
        predicted = self.step(states, actions).next_states.double().cpu().numpy()
        targets = states + deltas
        records = [
            prediction_error_record(name, predicted[:, index], targets[:, index], deltas[:, index])
            for index, name in enumerate(self.state_names)
        ]
        if self.reward == "learned":
            predicted_rewards = self.step(transitions.states, transitions.actions).rewards.double().cpu().numpy()
            records.append(prediction_error_record("reward", predicted_rewards, transitions.rewards, None))
        return pd.DataFrame.from_records(records, columns=ERROR_COLUMNS)

    # ------------------------------------------------------------ persistence
    def save(self, directory: str | Path) -> Path:
        """Write ``weights.pt`` (tensors only) and ``model.json`` into ``directory``."""
        self._check_fitted("save")
        return save_mlp_model(self, directory)

    @classmethod
    def load(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> MLPWorldModel:
        """Rebuild a model written by :meth:`save` (weights-only ``torch.load``)."""
        return load_mlp_model(cls, directory, device=device)

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters (JSON-ready; ``device`` is chosen again on load)."""
        return {
            "hidden_sizes": list(self.hidden_sizes), "reward": self.reward,
            "max_epochs": self.max_epochs, "batch_size": self.batch_size,
            "learning_rate": self.learning_rate, "patience": self.patience, "seed": self.seed,
            "chunk_size": self.chunk_size, "kernel_backend": self.kernel_backend,
            "progress": self.progress,
        }

    def __repr__(self) -> str:
        return f"MLPWorldModel(hidden_sizes={self.hidden_sizes}, reward={self.reward!r}, seed={self.seed})"


# ----------------------------------------------------------------------- helpers
def known_outcome(physics: Physics, next_states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rewards (float32) and terminal flags (bool) of the benchmark's task layer.

    Uses ``physics.outcome`` where a benchmark computes both in one pass (cart-pole).
    """
    outcome = getattr(physics, "outcome", None)
    if outcome is not None:
        rewards, terminals = outcome(next_states)
    else:
        rewards, terminals = physics.reward(next_states), physics.terminal(next_states)
    return rewards.to(torch.float32), terminals.to(torch.bool)


def absorbed_rows(transitions: Transitions) -> np.ndarray:
    """Rows whose state is already absorbing: terminal, and frozen (next state equals state)."""
    return transitions.terminals & np.all(transitions.states == transitions.next_states, axis=1)


def _dynamics_arrays(transitions: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (state, action) and targets (next state − state) of the non-absorbed rows."""
    keep = ~absorbed_rows(transitions)
    states = transitions.states[keep]
    inputs = np.concatenate([states, transitions.actions[keep]], axis=1)
    return inputs, transitions.next_states[keep] - states


def _outcome_arrays(transitions: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (next state) and targets (reward, terminal) of all rows."""
    inputs = transitions.next_states
    targets = np.stack([transitions.rewards, transitions.terminals.astype(np.float64)], axis=1)
    return inputs, targets
