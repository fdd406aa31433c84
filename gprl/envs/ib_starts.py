"""Real-dynamics evaluation of history policies on the Industrial Benchmark.

The IB is partially observable, so a start state is a full Markov state of the official
package, not an observation. Following docs/benchmarks.md §5, the real IB is run under the
data-generation policy (i.i.d. uniform actions) with its own seed; at the chosen start
times the instance is snapshotted (state and RNG) together with its window of the last H
observations, and every policy is rolled out from copies of those snapshots.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gprl.envs.industrial_benchmark import IndustrialBenchmarkEnv

DEFAULT_SETPOINTS = tuple(range(10, 101, 10))


@dataclass(frozen=True)
class IndustrialBenchmarkStart:
    """One branch point: the set point and the env snapshot (window included)."""

    setpoint: float
    snapshot: Any


def industrial_benchmark_starts(
    n: int,
    *,
    history: int = 30,
    rng: np.random.Generator,
    setpoints: Sequence[float] = DEFAULT_SETPOINTS,
    min_warmup: int | None = None,
    max_extra_warmup: int = 100,
) -> list[IndustrialBenchmarkStart]:
    """Draw ``n`` full IB states reached under random actions, cycling over ``setpoints``.

    Each start runs a fresh IB for at least ``history`` steps (so the window holds real
    observations) plus a random number of further steps below ``max_extra_warmup``.
    """
    if n < 1:
        raise ValueError(f"n must be positive, got {n}.")
    warmup = history if min_warmup is None else min_warmup
    starts = []
    for index in range(n):
        setpoint = setpoints[index % len(setpoints)]
        env = IndustrialBenchmarkEnv(setpoint=setpoint, history=history, horizon=10**9)
        env.reset(seed=int(rng.integers(2**31)))
        for _ in range(warmup + int(rng.integers(max_extra_warmup))):
            env.step(rng.uniform(-1.0, 1.0, size=3))
        starts.append(IndustrialBenchmarkStart(setpoint, env.snapshot()))
    return starts


def rollout_industrial_benchmark(
    policy: Any, starts: Sequence[IndustrialBenchmarkStart], horizon: int = 100
) -> np.ndarray:
    """Mean reward per step of ``policy`` from each start, shape ``(len(starts),)``.

    All starts advance in lockstep so the policy is called once per time step on a batch
    of flattened windows ``(n, H * 6)`` (raw values; the policy normalises them itself).
    """
    envs = []
    windows = []
    for start in starts:
        history = start.snapshot.settings[2]
        env = IndustrialBenchmarkEnv(setpoint=start.setpoint, history=history, horizon=10**9)
        windows.append(env.restore(start.snapshot))
        envs.append(env)
    totals = np.zeros(len(envs))
    for _ in range(horizon):
        inputs = np.stack(windows).reshape(len(envs), -1)
        actions = np.asarray(policy(inputs), dtype=np.float64).reshape(len(envs), -1)
        for index, env in enumerate(envs):
            window, reward, _, _, _ = env.step(actions[index])
            windows[index] = window
            totals[index] += reward
    return totals / horizon
