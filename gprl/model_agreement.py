"""Does a world model rank policies as the real Industrial Benchmark does?

Policy search only needs the model to order policies correctly over a rollout of T = 100
free-running steps, not to predict one step well, so this module measures that directly.
From the same branch points of the real IB (full package state and RNG, docs/benchmarks.md
§5), a set of diverse policies is rolled out on the model and on the real plant, and their
mean costs per step are compared:

* ``spearman``: rank correlation of the model's and the real costs over the policies;
* ``median_relative_error``: median over policies of |model − real| / real;
* open-loop RMSE of consumption c and fatigue f after 100 steps of the same random actions.

The policies (:func:`diverse_policies`): the zero action, the data's random policy (i.i.d.
uniform actions, the same sequence on model and plant), hand-made set-point followers, and
random equations from the paper's grow initialiser over the 180 lagged inputs.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from gprl.envs.ib_starts import (
    industrial_benchmark_starts,
    industrial_benchmark_trajectories,
    rollout_industrial_benchmark_many,
)
from gprl.envs.industrial_benchmark import IB_OBSERVATION_NAMES
from gprl.policy import Policy

C, F = IB_OBSERVATION_NAMES.index("c"), IB_OBSERVATION_NAMES.index("f")


class OpenLoopActions:
    """A "policy" that replays fixed actions ``(n_starts, T, 3)``: step ``t`` of every start.

    It counts its calls, so one object serves one rollout of up to T steps (model and plant
    each get their own copy). Picklable, for worker processes.
    """

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = np.asarray(actions, dtype=np.float64)
        self._step = 0

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        if self._step >= self.actions.shape[1]:
            raise RuntimeError(f"these open-loop actions cover {self.actions.shape[1]} steps; make a new object.")
        actions = self.actions[: len(inputs), self._step]
        self._step += 1
        return actions

    def __str__(self) -> str:
        return "random actions (the data's policy)"


@dataclass(frozen=True)
class NamedPolicy:
    """A policy to compare and where it came from (``zero``, ``random``, ``set_point`` or ``grow``)."""

    kind: str
    policy: Any


def diverse_policies(normalization: Any, *, n_starts: int, horizon: int, n_grow: int = 24,
                     seed: int = 0, history: int = 30) -> list[NamedPolicy]:
    """The zero action, random actions, 8 set-point followers and ``n_grow`` grow-initialiser equations.

    Args:
        normalization: the policies' input normalisation (a ``Normalization`` or its dict).
        n_starts, horizon: sizes of the random actions' sequence.
    """
    from gprl.gp.init import GrowInitializer
    from gprl.gp.primitive_set import default_primitive_set
    from gprl.search.inputs import policy_variables

    rng = np.random.default_rng(seed)
    options = {"action_low": -1.0, "action_high": 1.0, "history": history, "normalization": normalization}
    policies = [NamedPolicy("zero", Policy.from_strings(["0", "0", "0"], IB_OBSERVATION_NAMES, **options))]
    policies.append(NamedPolicy("random", OpenLoopActions(rng.uniform(-1.0, 1.0, size=(n_starts, horizon, 3)))))
    # Steer v, g, h towards set-point-dependent targets with different gains and lags (normalised units).
    for gain, lag, target in [(0.5, 0, "p_0"), (2.0, 0, "p_0"), (1.0, 3, "p_0"), (0.5, 0, "0 - p_0"),
                              (1.0, 0, "0"), (3.0, 1, "0.5 * p_0"), (1.0, 0, "f_0 - c_0"), (0.25, 2, "p_0 - f_0")]:
        expressions = [f"{gain} * ({target} - {name}_{min(lag, history - 1)})" for name in ("v", "g", "h")]
        policies.append(NamedPolicy("set_point", Policy.from_strings(expressions, IB_OBSERVATION_NAMES, **options)))
    primitive_set = default_primitive_set(policy_variables(IB_OBSERVATION_NAMES, history))
    initializer = GrowInitializer(min_depth=1, max_depth=4, max_nodes=40)
    for _ in range(n_grow):
        individual = initializer(primitive_set, rng, 3)
        policies.append(NamedPolicy("grow", Policy.from_tree(individual, primitive_set, history=history, **{
            key: value for key, value in options.items() if key != "history"})))
    return policies


def model_costs(model: Any, policies: Sequence[Any], windows: np.ndarray, horizon: int, *,
                max_rows: int = 8192) -> np.ndarray:
    """Mean cost per step (−mean reward) of each policy on a history model from start ``windows`` (n, H, 6).

    The policies are rolled out side by side, each on its own copy of the starts, so the model
    takes one step for all of them (up to ``max_rows`` rows a step) instead of one per policy.
    """
    costs = np.empty(len(policies))
    start = _rollout_states(model, windows)
    n_starts = len(start)
    width = int(np.prod(np.shape(windows)[1:]))  # the window part of a state: what policies read
    per_batch = max(1, max_rows // max(n_starts, 1))
    for first in range(0, len(policies), per_batch):
        batch = policies[first:first + per_batch]
        states = start.repeat(len(batch), *([1] * (start.dim() - 1)))
        total = torch.zeros(len(states), dtype=torch.float64)
        for _ in range(horizon):
            inputs = states.reshape(len(states), -1)[:, :width].double().numpy()
            actions = np.concatenate([
                np.asarray(policy(inputs[k * n_starts:(k + 1) * n_starts]), dtype=np.float64).reshape(n_starts, -1)
                for k, policy in enumerate(batch)])
            with torch.no_grad():
                states, rewards, _ = model.step(states, torch.as_tensor(actions, dtype=torch.float32))
            total += rewards.double()
        costs[first:first + len(batch)] = -(total / horizon).reshape(len(batch), n_starts).mean(dim=1).numpy()
    return costs


def open_loop_rmse(model: Any, windows: np.ndarray, real: np.ndarray, actions: np.ndarray) -> dict[str, float]:
    """RMSE of c and f between the model's and the real observations, at the last step and over all steps."""
    states = _rollout_states(model, windows)
    n_observed = np.shape(windows)[2]
    predicted = []
    for step in range(actions.shape[1]):
        with torch.no_grad():
            states, _, _ = model.step(states, torch.as_tensor(actions[:, step], dtype=torch.float32))
        predicted.append(states.reshape(len(states), -1)[:, :n_observed].double().numpy())  # the newest observation
    predicted = np.stack(predicted, axis=1)  # (n, T, 6), like the real observations
    errors = predicted - real
    return {
        f"rmse_{name}_step_{actions.shape[1]}": float(np.sqrt(np.mean(errors[:, -1, index] ** 2)))
        for name, index in (("c", C), ("f", F))
    } | {f"rmse_{name}_mean": float(np.sqrt(np.mean(errors[:, :, index] ** 2))) for name, index in (("c", C), ("f", F))}


def branch_point_costs(model: Any, policies: Sequence[Any], n_starts: int, horizon: int, *, seed: int,
                       workers: int | None = None) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """Mean cost per step of each policy on the model and on the real IB from the same ``n_starts``
    branch points (drawn from ``seed``, as ``gprl.evaluate`` draws its IB starts): the plant from
    its full state and RNG, the model from the points' observation windows.

    Returns:
        The model's costs, the real ones, and the branch points.
    """
    draw_starts = functools.partial(industrial_benchmark_starts, n_starts, history=int(model.history),
                                    rng=np.random.default_rng(seed))
    starts = copy.deepcopy(draw_starts)()  # a copy: the real rollouts draw the same starts again
    windows = np.stack([start.snapshot.window for start in starts])
    real = -np.array([values.mean() for values in
                      rollout_industrial_benchmark_many(policies, draw_starts, horizon, workers=workers)])
    return model_costs(model, [_fresh(policy) for policy in policies], windows, horizon), real, starts


def policy_agreement(model: Any, normalization: Any, *, n_starts: int = 50, horizon: int = 100, n_grow: int = 24,
                     seed: int = 0, workers: int | None = None) -> tuple[pd.DataFrame, dict[str, float]]:
    """Model against real IB costs of :func:`diverse_policies` from ``n_starts`` fresh branch points.

    Returns:
        One row per policy (kind, expression, model_cost, real_cost, relative_error) and the
        summary: spearman, median_relative_error, and the open-loop RMSE of c and f.
    """
    from scipy.stats import spearmanr

    history = int(model.history)
    named = diverse_policies(normalization, n_starts=n_starts, horizon=horizon, n_grow=n_grow, seed=seed,
                             history=history)
    policies = [item.policy for item in named]
    on_model, real, starts = branch_point_costs(model, policies, n_starts, horizon, seed=seed + 7_000, workers=workers)
    table = pd.DataFrame({
        "kind": [item.kind for item in named],
        "expression": [str(policy) for policy in policies],
        "model_cost": on_model,
        "real_cost": real,
    })
    table["relative_error"] = (table["model_cost"] - table["real_cost"]).abs() / table["real_cost"].abs()
    actions = np.random.default_rng(seed + 8_000).uniform(-1.0, 1.0, size=(n_starts, horizon, 3))
    windows = np.stack([start.snapshot.window for start in starts])  # before the trajectories step from them
    trajectories = industrial_benchmark_trajectories(starts, actions)
    summary = {
        "n_policies": len(table),
        "n_starts": n_starts,
        "spearman": float(spearmanr(table["model_cost"], table["real_cost"]).statistic),
        "median_relative_error": float(table["relative_error"].median()),
        **open_loop_rmse(model, windows, trajectories, actions),
    }
    return table, summary


def _rollout_states(model: Any, windows: np.ndarray) -> torch.Tensor:
    """What the model steps from start ``windows``: the windows, or its own states built from them."""
    windows = torch.as_tensor(np.asarray(windows, dtype=np.float32))
    build = getattr(model, "rollout_states", None)
    with torch.no_grad():
        return build(windows) if build is not None else windows


def _fresh(policy: Any) -> Any:
    """An unused copy of open-loop actions (they count their steps); other policies as they are."""
    return OpenLoopActions(policy.actions) if isinstance(policy, OpenLoopActions) else policy
