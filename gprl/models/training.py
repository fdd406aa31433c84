"""The training loop the world models share: Adam, minibatches, early stopping per net.

A model made of independent nets (one per state variable) trains them together with the
sum of their losses, but stops each at *its own* best validation epoch: the loop keeps a
copy of each net's best parameters and restores them at the end. Training ends when no
net has improved for ``patience`` epochs, or after ``max_epochs``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from gprl.progress import show_progress

logger = logging.getLogger(__name__)

ERROR_COLUMNS = ["variable", "rmse", "std", "relative_rmse", "delta_std", "relative_delta_rmse"]


def training_splits(
    transitions: Any, validation: Any | None, generalisation: Any | None, seed: int | None
) -> tuple[Any, Any, Any]:
    """Training, validation (early stopping) and generalisation (error report) sets.

    Without ``validation``, ``transitions`` is split 80/10/10 by whole episodes; otherwise it
    is all training data and errors are reported on ``generalisation`` (default ``validation``).
    """
    if validation is None:
        return transitions.split((0.8, 0.1, 0.1), seed=seed)
    return transitions, validation, validation if generalisation is None else generalisation


def moments(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column means and standard deviations; 1 for constant columns, which stay unscaled."""
    if len(values) == 0:
        return np.zeros(values.shape[1]), np.ones(values.shape[1])
    std = values.std(axis=0)
    return values.mean(axis=0), np.where(std > 1e-12, std, 1.0)


@dataclass(frozen=True)
class TrainingSettings:
    """How long and how fast to train; the model constructors' parameters of the same names."""

    max_epochs: int
    batch_size: int
    learning_rate: float
    patience: int
    progress: bool | None = None
    description: str = "training"
    n_threads: int | None = 1  # small nets train fastest single-threaded (see limited_threads)

    def __post_init__(self) -> None:
        for name in ("max_epochs", "batch_size", "patience"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")
        if not (isinstance(self.learning_rate, (int, float)) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate!r}.")


def train_with_early_stopping(
    parameters: Sequence[torch.nn.Parameter],
    groups: Sequence[Sequence[torch.Tensor]],
    batch_losses: Callable[[torch.Tensor], torch.Tensor],
    validation_losses: Callable[[], torch.Tensor],
    n_samples: int,
    settings: TrainingSettings,
    *,
    generator: torch.Generator,
    group_names: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Train with Adam and keep each group's best-validation parameters.

    Args:
        parameters: the leaf parameters Adam updates.
        groups: for each independent net, views of its parameters (``p[i]`` of stacked
            parameters, or a submodule's parameters); a group's views are snapshotted when
            its validation loss improves and written back at the end.
        batch_losses: maps a ``LongTensor`` of sample indices to per-group losses ``(n_groups,)``.
        validation_losses: per-group validation losses ``(n_groups,)`` (called without grad).
        n_samples: number of training samples the indices range over.

    Returns:
        The history: one row per epoch and group with ``epoch``, ``group``,
        ``train_loss``, ``validation_loss`` and ``best`` (whether it improved).
    """
    with limited_threads(settings.n_threads):
        return _train(parameters, groups, batch_losses, validation_losses, n_samples, settings, generator, group_names)


@contextlib.contextmanager
def limited_threads(n_threads: int | None) -> Iterator[None]:
    """Run torch ops with at most ``n_threads`` intra-op threads, restoring the setting after.

    Minibatches of a hundred rows through nets of ten units (or a GRU of 16-32 units) are
    dominated by per-op overhead; on a 2-core machine one thread was 1.5x faster than two
    when idle, and 30-60x faster when other processes kept the cores busy (OpenMP threads
    then wait for each other at every op).
    """
    previous = torch.get_num_threads()
    if n_threads is None or n_threads >= previous:
        yield
        return
    torch.set_num_threads(n_threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _train(
    parameters: Sequence[torch.nn.Parameter],
    groups: Sequence[Sequence[torch.Tensor]],
    batch_losses: Callable[[torch.Tensor], torch.Tensor],
    validation_losses: Callable[[], torch.Tensor],
    n_samples: int,
    settings: TrainingSettings,
    generator: torch.Generator,
    group_names: Sequence[str] | None,
) -> pd.DataFrame:
    n_groups = len(groups)
    names = list(group_names) if group_names is not None else [str(index) for index in range(n_groups)]
    parameters = list(parameters)
    # The fused CPU implementation of Adam cost about 2/3 of the default per step.
    fused = all(parameter.device.type == "cpu" and parameter.dtype == torch.float32 for parameter in parameters)
    optimizer = torch.optim.Adam(parameters, lr=settings.learning_rate, fused=fused or None)
    best_losses = torch.full((n_groups,), float("inf"), dtype=torch.float64)
    best_parameters = [[view.detach().clone() for view in group] for group in groups]
    epochs_without_improvement = 0
    records = []
    epochs = range(1, settings.max_epochs + 1)
    progress = None
    if show_progress(settings.progress):
        from tqdm.auto import tqdm

        progress = tqdm(epochs, desc=settings.description, leave=False)
        epochs = progress
    for epoch in epochs:
        train_sums = torch.zeros(n_groups, dtype=torch.float64)
        n_batches = 0
        order = torch.randperm(n_samples, generator=generator)
        for indices in order.split(settings.batch_size):
            losses = batch_losses(indices)
            optimizer.zero_grad(set_to_none=True)
            losses.sum().backward()
            optimizer.step()
            train_sums += losses.detach().double().cpu()
            n_batches += 1
        with torch.no_grad():
            validation = validation_losses().detach().double().cpu()
        improved = validation < best_losses
        for index in improved.nonzero().flatten().tolist():
            best_losses[index] = validation[index]
            best_parameters[index] = [view.detach().clone() for view in groups[index]]
        for index in range(n_groups):
            records.append(
                {
                    "epoch": epoch,
                    "group": names[index],
                    "train_loss": float(train_sums[index] / max(n_batches, 1)),
                    "validation_loss": float(validation[index]),
                    "best": bool(improved[index]),
                }
            )
        epochs_without_improvement = 0 if bool(improved.any()) else epochs_without_improvement + 1
        if progress is not None:
            progress.set_postfix(validation=float(validation.sum()), best=float(best_losses.sum()))
        if epochs_without_improvement >= settings.patience:
            break
    if progress is not None:
        progress.close()
    with torch.no_grad():
        for group, best in zip(groups, best_parameters):
            for view, value in zip(group, best):
                view.copy_(value)
    logger.info(
        "%s: %d epochs, best validation losses %s",
        settings.description,
        records[-1]["epoch"] if records else 0,
        ", ".join(f"{name}={loss:.4g}" for name, loss in zip(names, best_losses.tolist())),
    )
    return pd.DataFrame.from_records(
        records, columns=["epoch", "group", "train_loss", "validation_loss", "best"]
    )


def prediction_error_record(
    name: str, predicted: np.ndarray, target: np.ndarray, delta: np.ndarray | None
) -> dict[str, Any]:
    """One row of a model's error table: RMSE, and RMSE relative to the std of target and change."""
    rmse = float(np.sqrt(np.mean((predicted - target) ** 2))) if len(target) else float("nan")
    std = float(np.std(target)) if len(target) else float("nan")
    delta_std = float(np.std(delta)) if delta is not None and len(delta) else float("nan")
    return {
        "variable": name,
        "rmse": rmse,
        "std": std,
        "relative_rmse": rmse / std if std > 0 else float("nan"),
        "delta_std": delta_std,
        "relative_delta_rmse": rmse / delta_std if delta_std > 0 else float("nan"),
    }
