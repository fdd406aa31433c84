"""Run policies on the real task and report their returns as a tidy DataFrame.

Model returns are what the search optimises; these real returns are what a user trusts.
How a benchmark is rolled out follows its registry entry (:mod:`gprl.envs.registry`):

* ``kind="physics"`` (mountain car, cart-pole): one vectorised rollout per policy on the
  benchmark's pure physics, from the start distribution or from data states;
* ``kind="industrial"``: the official package, from full Markov states branched
  off a data-generation run (docs/benchmarks.md §5);
* ``kind="gymnasium"`` (any other env): the env itself, one episode per start, reset with
  seeds drawn from ``seed`` (its own start distribution; "data" starts are not possible
  because a gymnasium env cannot be put into a given state).
"""

from __future__ import annotations

import copy
import functools
import logging
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from gprl.data.start_states import START_STATE_PROTOCOLS, sample_start_states
from gprl.envs.registry import Benchmark, get_benchmark
from gprl.front import FrontEntry, ParetoFront
from gprl.policy import Policy
from gprl.progress import ProgressBar

logger = logging.getLogger(__name__)


def evaluate(
    front: Any,
    env: str | Benchmark,
    *,
    n_start_states: int = 1000,
    start_states: str = "initial",
    transitions: Any | None = None,
    seed: int | None = 1,
    horizon: int | None = None,
    gamma: float | None = None,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool | None = None,
    workers: int | None = None,
    quality: float | None = None,
) -> pd.DataFrame:
    """Score every policy of ``front`` (or a single ``Policy``) on the real task ``env``.

    Args:
        front: a :class:`~gprl.front.ParetoFront` (from a search or ``gprl.load_front``),
            one :class:`~gprl.policy.Policy`, or another policy object (callable on
            observations, with a ``history`` window length, e.g. a
            :class:`~gprl.baselines.networks.NeuralPolicy`).
        env: a benchmark name (``"cart-pole"``, ``"gprl/CartPole-v0"``), any registered
            gymnasium id, or a registry entry.
        start_states: ``"initial"`` (the task's start distribution) or ``"data"`` (states
            drawn from ``transitions``).
        seed: seeds the start states; use a different one than the search did.
        horizon, gamma: override the benchmark's T and γ (needed for gymnasium envs whose
            spec has no horizon and whose discount gprl cannot know).
        env_kwargs: constructor arguments of the physics or env (default: the data's).
        progress: show a progress bar over the entries; None: when a person watches (a
            terminal or a notebook).
        quality: also report, as ``real_return_quality``, the return under the paper's other
            reading of the discount, γ = quality^{1/(T−1)} (q = 0.05 gives 0.98506 for MC and
            0.97019 for CPB against the stated 0.985 and 0.97), from the same rollouts;
            benchmarks with pure physics only.
        workers: processes for the Industrial Benchmark, whose package steps one instance at
            a time (None: one per core for large fronts; the results are the same whatever
            the count).

    Returns:
        One row per entry: complexity, model_return, real_return, success_rate (the share of
        starts that reach the goal for MC, that never fail for CPB; NaN where the task has
        no absorbing states), expression. Returns of ``per_step`` benchmarks (the IB) are
        mean rewards per step, as the paper reports them.
    """
    entries = _entries(front)
    if isinstance(n_start_states, bool) or not isinstance(n_start_states, int) or n_start_states < 1:
        raise ValueError(f"n_start_states must be a positive int, got {n_start_states!r}.")
    if start_states not in START_STATE_PROTOCOLS:
        raise ValueError(f"start_states must be 'initial' or 'data', got {start_states!r}.")
    if start_states == "data" and transitions is None:
        raise ValueError("start_states='data' needs the transitions to draw from; pass transitions=...")
    benchmark = get_benchmark(env)
    _check_variables(entries, benchmark)
    rng = np.random.default_rng(seed)
    kwargs = dict(env_kwargs if env_kwargs is not None else (getattr(transitions, "env_kwargs", None) or {}))
    quality = quality if benchmark.kind == "physics" else None
    scores = _score(benchmark, entries, start_states, transitions, n_start_states, rng, horizon, gamma, kwargs, progress,
                    workers, quality)
    table = pd.DataFrame(
        {
            "complexity": [entry.complexity for entry in entries],
            "model_return": [entry.model_return for entry in entries],
            "real_return": [score[0] for score in scores],
            "success_rate": [score[1] for score in scores],
            "expression": [str(entry.policy) for entry in entries],
        }
    )
    if quality is not None:
        table.insert(3, "real_return_quality", [score[2] for score in scores])
    return table


def _check_variables(entries: Sequence[FrontEntry], benchmark: Benchmark) -> None:
    """A policy reads observation column i as its variable i: the names must be the task's, in order."""
    if benchmark.state_names is None:
        return
    expected = tuple(benchmark.state_names)
    for entry in entries:
        names = getattr(entry.policy, "base_variable_names", None)  # a NeuralPolicy is built from the task itself
        if names is not None and tuple(names) != expected:
            names = tuple(names)
            raise ValueError(
                f"the policies read the variables ({', '.join(names[:8])}), but {benchmark.id} observes "
                f"({', '.join(expected[:8])}) in this order; a policy would read each observation column as "
                "the wrong variable. Score it on the task it was learned for, or fix the front's variables."
            )


def _score(
    benchmark: Benchmark,
    entries: Sequence[FrontEntry],
    protocol: str,
    transitions: Any,
    n: int,
    rng: np.random.Generator,
    horizon: int | None,
    gamma: float | None,
    kwargs: dict[str, Any],
    progress: bool | None,
    workers: int | None = None,
    quality: float | None = None,
) -> list[tuple[float, ...]]:
    if benchmark.kind == "industrial":
        return _evaluate_industrial_benchmark(entries, n, rng, horizon or benchmark.checked_horizon(), kwargs, progress,
                                              workers)
    if benchmark.kind == "gymnasium":
        if protocol != "initial":
            raise ValueError(
                f"{benchmark.id} is stepped through gymnasium, which cannot start an episode in a "
                "given state; evaluate it with start_states='initial' (its own reset distribution)."
            )
        return _evaluate_gymnasium(benchmark, entries, n, rng, benchmark.checked_horizon(horizon),
                                   benchmark.checked_gamma(gamma), kwargs, progress)
    physics = benchmark.make_physics(**kwargs)
    # The search's sampler, so "data" means distinct data states here as on the model.
    starts = sample_start_states(protocol, n=n, rng=rng, physics=physics, transitions=transitions, history=0)
    scores = []
    steps = horizon or physics.horizon
    second = None if quality is None else float(quality ** (1.0 / (steps - 1))) if steps > 1 else 1.0
    for entry in _progress(entries, progress, benchmark.name):
        result = rollout_returns(physics, entry.policy, starts, steps, gamma if gamma is not None else physics.gamma,
                                 second_gamma=second)
        score = (float(result[0].mean()), benchmark.success_rate(float(result[1].mean())))
        scores.append(score if second is None else (*score, float(result[2].mean())))
    return scores


def rollout_returns(
    physics: Any, policy: Any, starts: np.ndarray, horizon: int, gamma: float, *, second_gamma: float | None = None
) -> tuple[np.ndarray, ...]:
    """Discounted return and whether an absorbing state was reached, per start state; with
    ``second_gamma`` also the return under that discount, from the same rollout."""
    states = np.array(starts, dtype=np.float64)
    returns = np.zeros(len(states))
    second = np.zeros(len(states))
    absorbed = np.asarray(physics.terminal(states), dtype=bool)
    discount, second_discount = 1.0, 1.0
    for _ in range(horizon):
        actions = policy(states)
        states, rewards, terminals = physics.step(states, np.asarray(actions, dtype=np.float64).reshape(len(states), -1))
        returns += discount * rewards
        absorbed |= np.asarray(terminals, dtype=bool)
        discount *= gamma
        if second_gamma is not None:
            second += second_discount * rewards
            second_discount *= second_gamma
    return (returns, absorbed) if second_gamma is None else (returns, absorbed, second)


def _evaluate_gymnasium(
    benchmark: Benchmark,
    entries: Sequence[FrontEntry],
    n: int,
    rng: np.random.Generator,
    horizon: int,
    gamma: float,
    kwargs: dict[str, Any],
    progress: bool | None,
) -> list[tuple[float, float]]:
    """Episodes on the env itself; every entry sees the same reset seeds (common random numbers)."""
    import gymnasium

    seeds = rng.integers(2**31 - 1, size=n)
    env = gymnasium.make(benchmark.id, **kwargs)
    scores = []
    try:
        for entry in _progress(entries, progress, benchmark.name):
            returns = np.empty(n)
            for index, episode_seed in enumerate(seeds):
                returns[index] = _episode_return(env, entry.policy, int(episode_seed), horizon, gamma)
            scores.append((float(returns.mean()), float("nan")))
    finally:
        env.close()
    return scores


def _episode_return(env: Any, policy: Any, seed: int, horizon: int, gamma: float) -> float:
    observation, _ = env.reset(seed=seed)
    total, discount = 0.0, 1.0
    for _ in range(horizon):
        action = np.asarray(policy(np.asarray(observation, dtype=np.float64).reshape(-1)), dtype=np.float64)
        observation, reward, terminated, truncated, _ = env.step(action.astype(env.action_space.dtype))
        total += discount * float(reward)
        discount *= gamma
        if terminated or truncated:
            break
    return total


def _evaluate_industrial_benchmark(
    entries: Sequence[FrontEntry],
    n_start_states: int,
    rng: np.random.Generator,
    horizon: int,
    env_kwargs: dict[str, Any],
    progress: bool | None,
    workers: int | None,
) -> list[tuple[float, float]]:
    from gprl.envs.ib_starts import industrial_benchmark_starts, rollout_industrial_benchmark_many

    history = max(int(getattr(entry.policy, "history", 0) or 0) for entry in entries) or 30
    setpoints = env_kwargs.get("setpoints")
    options = {"setpoints": tuple(setpoints)} if setpoints else {}
    # A copy of the generator: worker processes draw the very same starts (snapshots do not pickle).
    draw_starts = functools.partial(industrial_benchmark_starts, n_start_states, history=history,
                                    rng=copy.deepcopy(rng), **options)
    with ProgressBar(progress, total=len(entries), description="evaluating on Industrial Benchmark",
                     unit="policy") as bar:
        rewards = rollout_industrial_benchmark_many([entry.policy for entry in entries], draw_starts, horizon,
                                                    workers=workers, on_done=bar.update)
    return [(float(values.mean()), float("nan")) for values in rewards]


def _entries(front: Any) -> list[FrontEntry]:
    """The front's entries, or a single policy as one entry of unknown complexity."""
    if isinstance(front, Policy) or _is_policy_like(front):
        return [FrontEntry(float("nan"), float("nan"), front)]
    if not isinstance(front, ParetoFront):
        raise TypeError(
            f"evaluate() takes a ParetoFront (search.pareto_front_ or gprl.load_front(path)) or a "
            f"Policy, got {type(front).__name__}."
        )
    if not len(front):
        raise ValueError("the front has no entries to evaluate.")
    return list(front)


def _is_policy_like(candidate: Any) -> bool:
    """Any other deployable policy, e.g. the NN baseline's: observations -> clipped actions,
    with the window length (``history``) it reads."""
    return callable(candidate) and isinstance(getattr(candidate, "history", None), int) and not isinstance(
        candidate, (ParetoFront, type))


def _progress(items: Sequence[Any], enabled: bool | None, description: str) -> Iterable[Any]:
    with ProgressBar(enabled, total=len(items), description=f"evaluating on {description}", unit="policy") as bar:
        for item in items:
            yield item
            bar.update()
