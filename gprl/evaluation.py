"""Run policies on the real dynamics and report their returns as a tidy DataFrame.

Model returns are what the search optimises; these real-dynamics returns are what a user
trusts. Mountain car and cart-pole are evaluated in one vectorised rollout per policy on
the benchmark's physics; the Industrial Benchmark is rolled out on the official package
from full Markov states branched off a data-generation run (spec §5).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from gprl.envs import make_physics, resolve_benchmark
from gprl.envs.physics import Physics

logger = logging.getLogger(__name__)

INDUSTRIAL_BENCHMARK = "gprl/IndustrialBenchmark-v0"
# What reaching an absorbing state means per benchmark: a success (goal) or a failure.
ABSORBING_IS_SUCCESS = {"gprl/MountainCar-v0": True, "gprl/CartPole-v0": False}


@dataclass(frozen=True)
class _Entry:
    complexity: float
    model_return: float
    policy: Any


def evaluate(
    front: Iterable[Any],
    env: str,
    *,
    n_start_states: int = 1000,
    start_states: str = "initial",
    transitions: Any | None = None,
    seed: int | None = 1,
    horizon: int | None = None,
    gamma: float | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> pd.DataFrame:
    """Score every policy of ``front`` on the real dynamics of ``env``.

    Args:
        front: a ``ParetoFront``, a loaded ``front.json`` or any iterable of objects with
            ``policy`` and ``complexity`` (and optionally ``model_return``/``fitness``).
        start_states: ``"initial"`` (the benchmark's start distribution) or ``"data"``
            (states drawn uniformly from ``transitions``).
        seed: seeds the start states; use a different one than the search did.

    Returns:
        One row per entry: complexity, model_return, real_return, success_rate (MC: share of
        starts that reach the goal; CPB: share that never fail; IB: NaN), expression. The
        Industrial Benchmark's returns are mean rewards per step, as the paper reports them.
    """
    entries = [_as_entry(item) for item in front]
    if not entries:
        raise ValueError("the front has no entries to evaluate.")
    if n_start_states < 1:
        raise ValueError(f"n_start_states must be positive, got {n_start_states}.")
    if start_states not in ("initial", "data"):
        raise ValueError(f"start_states must be 'initial' or 'data', got {start_states!r}.")
    if start_states == "data" and transitions is None:
        raise ValueError("start_states='data' needs the transitions to draw from; pass transitions=...")
    benchmark = resolve_benchmark(env)
    rng = np.random.default_rng(seed)
    if benchmark == INDUSTRIAL_BENCHMARK:
        scores = _evaluate_industrial_benchmark(entries, n_start_states, rng, horizon, env_kwargs or {})
    else:
        kwargs = dict(env_kwargs if env_kwargs is not None else (getattr(transitions, "env_kwargs", None) or {}))
        physics = make_physics(benchmark, **kwargs)
        starts = _start_states(physics, start_states, transitions, n_start_states, rng)
        scores = [
            _rollout_physics(physics, entry.policy, starts, horizon or physics.horizon, gamma or physics.gamma)
            for entry in entries
        ]
        success = ABSORBING_IS_SUCCESS.get(benchmark, True)
        scores = [(ret, absorbed if success else 1.0 - absorbed) for ret, absorbed in scores]
    return pd.DataFrame(
        {
            "complexity": [entry.complexity for entry in entries],
            "model_return": [entry.model_return for entry in entries],
            "real_return": [score[0] for score in scores],
            "success_rate": [score[1] for score in scores],
            "expression": [_expression_text(entry.policy) for entry in entries],
        }
    )


def rollout_returns(
    physics: Physics, policy: Any, starts: np.ndarray, horizon: int, gamma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Discounted return and whether an absorbing state was reached, per start state."""
    states = np.array(starts, dtype=np.float64)
    returns = np.zeros(len(states))
    absorbed = np.asarray(physics.terminal(states), dtype=bool)
    discount = 1.0
    for _ in range(horizon):
        actions = policy(states)
        states, rewards, terminals = physics.step(states, np.asarray(actions, dtype=np.float64).reshape(len(states), -1))
        returns += discount * rewards
        absorbed |= np.asarray(terminals, dtype=bool)
        discount *= gamma
    return returns, absorbed


def _rollout_physics(physics: Physics, policy: Any, starts: np.ndarray, horizon: int, gamma: float) -> tuple[float, float]:
    returns, absorbed = rollout_returns(physics, policy, starts, horizon, gamma)
    return float(returns.mean()), float(absorbed.mean())


def _start_states(
    physics: Physics, protocol: str, transitions: Any | None, n: int, rng: np.random.Generator
) -> np.ndarray:
    if protocol == "initial":
        return physics.sample_initial(rng, n)
    rows = rng.integers(0, len(transitions), size=n)
    return np.asarray(transitions.states[rows], dtype=np.float64)


def _evaluate_industrial_benchmark(
    entries: Sequence[_Entry],
    n_start_states: int,
    rng: np.random.Generator,
    horizon: int | None,
    env_kwargs: dict[str, Any],
) -> list[tuple[float, float]]:
    from gprl.envs.ib_starts import industrial_benchmark_starts, rollout_industrial_benchmark

    history = max(int(getattr(entry.policy, "history", 0) or 0) for entry in entries) or 30
    setpoints = env_kwargs.get("setpoints")
    options = {"setpoints": tuple(setpoints)} if setpoints else {}
    starts = industrial_benchmark_starts(n_start_states, history=history, rng=rng, **options)
    scores = []
    for entry in entries:
        rewards = rollout_industrial_benchmark(entry.policy, starts, horizon or 100)
        scores.append((float(rewards.mean()), float("nan")))
    return scores


def _as_entry(item: Any) -> _Entry:
    policy = getattr(item, "policy", None)
    if policy is None or not callable(policy):
        raise TypeError(
            f"front entries need a callable .policy and a .complexity; got {type(item).__name__}."
        )
    model_return = getattr(item, "model_return", None)
    if model_return is None:
        model_return = getattr(item, "fitness", float("nan"))
    return _Entry(complexity=item.complexity, model_return=float(model_return), policy=policy)


def _expression_text(policy: Any) -> str:
    return str(policy)
