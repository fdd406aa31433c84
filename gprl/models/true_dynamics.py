"""TrueDynamicsModel: a benchmark's exact physics behind the world-model interface.

Policy search on the true dynamics is the paper's reference ("GPRL on the real system"),
and comparing a learned model with the physics it imitates (:func:`open_loop_errors`)
shows how far its rollouts can be trusted.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import torch

from gprl.models.base import StepResult, checked_batch
from gprl.models.serialization import read_model, save_model

if TYPE_CHECKING:
    from gprl.data import Transitions
    from gprl.envs.physics import Physics


class TrueDynamicsModel:
    """The real dynamics of a benchmark as a world model; ``fit`` does nothing.

    Args:
        benchmark: a gprl benchmark id or alias (``"gprl/CartPole-v0"``, ``"cart-pole"``),
            or a ``Physics`` object.
        device: torch device of the returned tensors.
        **physics_kwargs: constructor arguments of the physics (only with a benchmark id).

    Steps run ``physics.step`` on float64 tensors (``dtype``), so the absorbing states freeze
    exactly as in the real env. The Industrial Benchmark has no pure physics and is not
    supported (see ``gprl.envs.make_physics``).
    """

    history = 0
    registry_name = "true-dynamics"
    dtype = torch.float64

    def __init__(self, benchmark: str | Physics, *, device: str | torch.device = "cpu", **physics_kwargs: Any) -> None:
        if isinstance(benchmark, str):
            from gprl.envs import make_physics

            self.physics = make_physics(benchmark, **physics_kwargs)
        else:
            if physics_kwargs:
                raise ValueError(
                    f"physics keyword arguments {sorted(physics_kwargs)} apply to a benchmark id, not "
                    "to a Physics object; build the Physics with them instead."
                )
            if not callable(getattr(benchmark, "step", None)):
                raise TypeError(
                    f"benchmark must be a gprl benchmark id or a Physics object, got {type(benchmark).__name__}."
                )
            self.physics = benchmark
        self.device = torch.device(device)
        self.benchmark = self.physics.benchmark
        self.state_names = tuple(self.physics.state_names)
        self.action_names = tuple(self.physics.action_names)
        self.action_low = tuple(float(value) for value in self.physics.action_low)
        self.action_high = tuple(float(value) for value in self.physics.action_high)

    @classmethod
    def options_from_data(cls, transitions: Transitions) -> dict[str, Any]:
        """The constructor arguments that make this model the plant ``transitions`` came from
        (its benchmark and physics parameters): what ``gprl run --world-model true-dynamics``
        and ``gprl fit`` pass.

        Raises:
            ValueError: the data name no gprl physics benchmark (a user's own plant has no true
                dynamics here).
        """
        from gprl.envs.registry import get_benchmark  # never imports what a file names

        try:
            benchmark = None if transitions.benchmark is None else get_benchmark(transitions.benchmark)
        except LookupError:
            benchmark = None
        if benchmark is None or benchmark.kind != "physics":
            raise ValueError(
                f"the true-dynamics model needs data from a gprl physics benchmark (mountain car, "
                f"cart-pole); this data is from {transitions.benchmark or 'an unnamed plant'}. "
                "Choose a learned world model (--world-model mlp)."
            )
        return {"benchmark": benchmark.id, **transitions.env_kwargs}

    def fit(self, transitions: Transitions | None = None, *args: Any, **kwargs: Any) -> TrueDynamicsModel:
        """Nothing to learn; checks that ``transitions`` (if given) have this benchmark's states."""
        if transitions is not None and tuple(transitions.state_names) != self.state_names:
            raise ValueError(
                f"the data has states {tuple(transitions.state_names)}, but {self.benchmark} has "
                f"{self.state_names}; use the physics of the benchmark the data came from."
            )
        return self

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """``physics.step`` on float64 tensors: clipped actions, frozen absorbing states."""
        states, actions = checked_batch(self, states, actions, torch.float64)
        next_states, rewards, terminals = self.physics.step(states, actions)
        return StepResult(next_states, rewards.to(torch.float64), terminals.to(torch.bool))

    def save(self, directory: str | Path) -> Path:
        """Write the benchmark id and physics parameters as JSON (and an empty weights file)."""
        metadata = {"benchmark": self.benchmark, "physics_kwargs": self.physics.to_kwargs()}
        return save_model(directory, self.registry_name, metadata, {})

    @classmethod
    def load(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> TrueDynamicsModel:
        """Rebuild the model from its saved benchmark id and physics parameters."""
        metadata, _ = read_model(directory, cls.registry_name)
        return cls(metadata["benchmark"], device=device, **metadata["physics_kwargs"])

    def __repr__(self) -> str:
        return f"TrueDynamicsModel({self.benchmark!r})"


def open_loop_errors(
    model: Any,
    physics: Physics | str,
    start_states: np.ndarray | torch.Tensor,
    n_steps: int = 50,
    *,
    seed: int | None = 0,
) -> pd.DataFrame:
    """RMSE per variable and step between model and real rollouts under the same random actions.

    From each start state, the model and the real physics both apply the same i.i.d.
    uniform actions for ``n_steps`` steps, open loop (neither is corrected by the other).
    Both follow the task's absorbing semantics, as policy search does: the real state
    freezes when the physics says terminal, the model's when the model says so. Every
    rollout is compared at every step, so a model that fails too early or too late shows.

    Returns:
        A tidy frame with ``step`` (1 … n_steps), ``variable``, ``rmse`` and ``n_rollouts``
        (rollouts still compared at that step); ``summarise_open_loop_errors`` condenses it.
    """
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}.")
    if int(getattr(model, "history", 0) or 0):
        raise ValueError(
            "open_loop_errors compares Markov models with pure physics; history models (the "
            "Industrial Benchmark) have no physics to compare with."
        )
    if isinstance(physics, str):
        from gprl.envs import make_physics

        physics = make_physics(physics)
    real = np.array(torch.as_tensor(start_states).double().cpu().numpy(), dtype=np.float64)
    if real.ndim != 2 or real.shape[1] != len(model.state_names):
        raise ValueError(f"start_states must have shape (n, {len(model.state_names)}), got {real.shape}.")
    rng = np.random.default_rng(seed)
    low, high = np.asarray(physics.action_low, dtype=np.float64), np.asarray(physics.action_high, dtype=np.float64)
    predicted = torch.as_tensor(real, dtype=getattr(model, "dtype", torch.float32), device=model.device)
    model_frozen = torch.as_tensor(np.asarray(physics.terminal(real), dtype=bool), device=model.device)
    records = []
    with torch.no_grad():
        for step in range(1, n_steps + 1):
            actions = rng.uniform(low, high, size=(len(real), len(low)))
            real, _, _ = physics.step(real, actions)  # physics.step freezes absorbed states itself
            action_tensor = torch.as_tensor(actions, dtype=predicted.dtype, device=model.device)
            result = model.step(predicted, action_tensor)
            predicted = torch.where(model_frozen.unsqueeze(1), predicted, result.next_states)
            model_frozen = model_frozen | result.terminals.to(torch.bool)
            errors = predicted.double().cpu().numpy() - real
            for index, name in enumerate(model.state_names):
                rmse = float(np.sqrt(np.mean(errors[:, index] ** 2)))
                records.append({"step": step, "variable": name, "rmse": rmse, "n_rollouts": len(real)})
    return pd.DataFrame.from_records(records, columns=["step", "variable", "rmse", "n_rollouts"])


def summarise_open_loop_errors(errors: pd.DataFrame, steps: Sequence[int] = (1, 10, 50)) -> pd.DataFrame:
    """One row per variable: ``rmse_step_<k>`` for each of ``steps`` (if rolled out) and ``rmse_mean``."""
    rows = []
    for variable, group in errors.groupby("variable", sort=False):
        by_step = group.set_index("step")["rmse"]
        row: dict[str, Any] = {"variable": variable}
        for step in steps:
            row[f"rmse_step_{step}"] = float(by_step.get(step, float("nan")))
        row["rmse_mean"] = float(by_step.mean())
        rows.append(row)
    return pd.DataFrame.from_records(rows)
