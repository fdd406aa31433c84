"""Real-dynamics evaluation of history policies on the Industrial Benchmark.

The IB is partially observable, so a start state is a full Markov state of the official
package, not an observation. Following docs/benchmarks.md §5, the real IB is run under the
data-generation policy (i.i.d. uniform actions) with its own seed; at the chosen start
times the instance is snapshotted (state and RNG) together with its window of the last H
observations, and every policy is rolled out from copies of those snapshots.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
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


def industrial_benchmark_trajectories(starts: Sequence[IndustrialBenchmarkStart], actions: np.ndarray) -> np.ndarray:
    """The real observations after each of ``actions`` ``(n_starts, T, 3)``, shape ``(n_starts, T, 6)``.

    Open loop, from copies of the starts' snapshots: what a world model's free-running
    prediction is compared with.
    """
    actions = np.asarray(actions, dtype=np.float64)
    if actions.ndim != 3 or actions.shape[0] != len(starts) or actions.shape[2] != 3:
        raise ValueError(f"actions must have shape ({len(starts)}, T, 3), got {actions.shape}.")
    observations = np.empty((len(starts), actions.shape[1], 6))
    for index, start in enumerate(starts):
        env = IndustrialBenchmarkEnv(setpoint=start.setpoint, history=start.snapshot.settings[2], horizon=10**9)
        env.restore(start.snapshot)
        for step in range(actions.shape[1]):
            window, _, _, _, _ = env.step(actions[index, step])
            observations[index, step] = window[0] if window.ndim == 2 else window
    return observations


# A front's evaluation is this many IB steps or more before worker processes pay for their start-up
# (~1 s each, against ~0.12 ms per package step).
PARALLEL_STEPS = 50_000


def rollout_industrial_benchmark_many(
    policies: Sequence[Any],
    draw_starts: Callable[[], Sequence[IndustrialBenchmarkStart]],
    horizon: int = 100,
    *,
    workers: int | None = None,
    on_done: Callable[[int], None] | None = None,
) -> list[np.ndarray]:
    """:func:`rollout_industrial_benchmark` for each of ``policies``, spread over processes.

    The package steps one instance at a time in Python (docs/benchmarks.md §3.6), so a front
    of 50 entries x 100 starts x 100 steps is 5 * 10^5 steps, about a minute in one process.
    Every (policy, start) rollout begins from its own copy of the start's snapshot, RNG
    included, so which process runs it cannot change its rewards: the results are those of
    the sequential loop, bit for bit.

    Args:
        policies: picklable callables (``gprl.Policy`` is) from flattened windows to actions.
        draw_starts: a picklable function returning the starts (e.g. a ``functools.partial``
            of :func:`industrial_benchmark_starts` with a seeded generator), called on copies
            so that every process draws the same starts. (The package's snapshots hold a
            lambda and cannot be pickled, so the workers draw them themselves.)
        workers: processes; None: one per usable core when the job is large enough to pay
            for them (:data:`PARALLEL_STEPS`), else 1 (in this process).
        on_done: called with the number of policies just finished (a progress bar's update).
    """
    from gprl.threads import usable_cores

    if isinstance(workers, bool) or not (workers is None or (isinstance(workers, int) and workers >= 1)):
        raise ValueError(f"workers must be a positive int or None, got {workers!r}.")
    starts = copy.deepcopy(draw_starts)()  # a copy: its generator stays unused for the workers' draws
    if workers is None:
        large = len(policies) * len(starts) * horizon >= PARALLEL_STEPS
        workers = min(usable_cores(), len(policies)) if large else 1
    if workers == 1 or len(policies) <= 1:
        results = []
        for policy in policies:
            results.append(rollout_industrial_benchmark(policy, starts, horizon))
            if on_done is not None:
                on_done(1)
        return results
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: the parent may hold torch's OpenMP threads, which do not survive a fork.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_draw_worker_starts,
                             initargs=(draw_starts,)) as pool:
        futures = {pool.submit(_worker_rollout, policy, horizon): index for index, policy in enumerate(policies)}
        results: list[np.ndarray] = [np.empty(0)] * len(policies)
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            if on_done is not None:
                on_done(1)
    return results


_worker_starts: Sequence[IndustrialBenchmarkStart] = ()


def _draw_worker_starts(draw_starts: Callable[[], Sequence[IndustrialBenchmarkStart]]) -> None:
    global _worker_starts
    _worker_starts = copy.deepcopy(draw_starts)()


def _worker_rollout(policy: Any, horizon: int) -> np.ndarray:
    return rollout_industrial_benchmark(policy, _worker_starts, horizon)
