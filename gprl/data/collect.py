"""Collect random-action batch data from a benchmark, an env or a physics.

What a name means is the registry's business (:func:`gprl.envs.registry.get_benchmark`):
this module asks it for the benchmark's ``kind`` and dispatches to the matching protocol in
:mod:`gprl.data.protocols`, so a new benchmark needs no change here.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from gprl.data import protocols
from gprl.data.protocols import ACTION_PROCESSES
from gprl.data.transitions import Transitions
from gprl.envs.physics import Physics
from gprl.envs.registry import Benchmark, get_benchmark

logger = logging.getLogger(__name__)

IB_SETPOINTS = tuple(range(10, 101, 10))


@dataclass(frozen=True)
class _Source:
    """What ``collect_transitions`` steps: a physics, the IB, or a gymnasium env it may own."""

    kind: str
    benchmark: Benchmark | None = None
    physics: Physics | None = None
    env: gymnasium.Env | None = None
    owned: bool = False
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def default_n_transitions(self) -> int:
        return self.benchmark.n_transitions if self.benchmark is not None else 10_000


def collect_transitions(
    env: str | gymnasium.Env | Physics,
    n_transitions: int | None = None,
    *,
    seed: int | None = 0,
    episode_length: int | None = None,
    action_process: str = "iid",
    action_step_std: float = 0.1,
    setpoints: Sequence[float] | None = None,
    history: int | None = None,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    progress: bool | None = None,
    **env_kwargs: Any,
) -> Transitions:
    """Collect random-action batch data from an env, following the paper's protocols.

    Args:
        env: a benchmark name (``"cart-pole"``), a gymnasium id (``"Pendulum-v1"``, or
            ``"package.module:Env-v0"``, which imports ``package.module``), an ``Env`` or a
            ``Physics``. Benchmarks with pure physics are simulated all episodes at once;
            the Industrial Benchmark and other envs step one env.
        n_transitions: rows to collect; default the benchmark's data set size (10,000;
            100,000 for the Industrial Benchmark). The last episode is cut short when
            episodes do not divide it.
        seed: seeds the one ``np.random.Generator`` behind every draw (start states, actions,
            env seeds); the same seed gives identical data.
        episode_length: steps per episode; default 100 (1,000 for the Industrial Benchmark;
            the env's ``max_episode_steps`` or 1,000 for other envs, which may end sooner).
        action_process: ``"iid"`` (uniform in the action bounds each step) or
            ``"random_walk"`` (``a[t+1] = clip(a[t] + N(0, σ²))``, ``a[0]`` uniform).
        action_step_std: σ of the random walk as a fraction of half the action range.
        setpoints: Industrial Benchmark set points, episodes cycling through them; default
            10, 20, …, 100.
        history: window length stored as metadata; default the benchmark's (30 for the
            Industrial Benchmark, 0 otherwise).
        state_names: names of a gymnasium env's observation elements, which policies use as
            variables (``("cos_theta", "sin_theta", "theta_dot")`` for ``Pendulum-v1``);
            default ``x0, x1, ...``. gprl benchmarks name their own states.
        action_names: names of a gymnasium env's actions; default ``a0, a1, ...``.
        progress: show a progress bar (Industrial Benchmark and other gymnasium envs); None: when
            a person watches (a terminal or a notebook), see :mod:`gprl.progress`.
        **env_kwargs: constructor arguments of the physics or env (``force_scale=5.0``),
            stored in ``Transitions.env_kwargs``.
    """
    if action_process not in ACTION_PROCESSES:
        raise ValueError(
            f"action_process must be one of {list(ACTION_PROCESSES)}, got {action_process!r}."
        )
    action_step_std = float(action_step_std)
    if not math.isfinite(action_step_std) or action_step_std < 0:
        raise ValueError(f"action_step_std must be a non-negative number, got {action_step_std!r}.")
    source = _resolve_source(env, env_kwargs)
    if setpoints is not None and source.kind != "industrial":
        raise ValueError(f"setpoints only apply to the Industrial Benchmark, not to {env!r}.")
    _check_names_apply(source, env, state_names, action_names)
    rng = np.random.default_rng(seed)
    options = {"action_process": action_process, "action_step_std": action_step_std, "rng": rng}
    if source.kind == "physics":
        n, length = _sizes(n_transitions, episode_length, source.default_n_transitions, 100)
        transitions = protocols.collect_from_physics(source.physics, n, length, **options)
    elif source.kind == "industrial":
        n, length = _sizes(n_transitions, episode_length, source.default_n_transitions, 1_000)
        setpoints = IB_SETPOINTS if setpoints is None else tuple(setpoints)
        if not setpoints:
            raise ValueError("setpoints must hold at least one set point, got an empty sequence.")
        transitions = protocols.collect_industrial_benchmark(
            source.benchmark.id, source.env_kwargs, setpoints, n, length, progress=progress, **options
        )
        history = source.benchmark.history if history is None else history
    else:
        transitions = _collect_from_env(
            source, n_transitions, episode_length, state_names, action_names, progress, options
        )
    if history is not None:
        transitions = dataclasses.replace(transitions, history=history)
    logger.info(
        "collected %d transitions in %d episodes from %s",
        len(transitions),
        transitions.n_episodes,
        transitions.benchmark,
    )
    return transitions


def _collect_from_env(
    source: _Source,
    n_transitions: int | None,
    episode_length: int | None,
    state_names: Sequence[str] | None,
    action_names: Sequence[str] | None,
    progress: bool | None,
    options: dict[str, Any],
) -> Transitions:
    """Step a gymnasium env, closing it afterwards where ``collect_transitions`` made it."""
    env = source.env
    default_length = getattr(getattr(env, "spec", None), "max_episode_steps", None) or 1_000
    n, length = _sizes(n_transitions, episode_length, source.default_n_transitions, default_length)
    try:
        return protocols.collect_from_gymnasium(
            env,
            source.env_kwargs,
            n,
            length,
            progress=progress,
            state_names=state_names,
            action_names=action_names,
            **options,
        )
    finally:
        if source.owned:
            env.close()


def _sizes(
    n_transitions: int | None, episode_length: int | None, default_n: int, default_length: int
) -> tuple[int, int]:
    n = default_n if n_transitions is None else n_transitions
    length = default_length if episode_length is None else episode_length
    for name, value in (("n_transitions", n), ("episode_length", length)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}.")
    return int(n), int(length)


def _check_names_apply(
    source: _Source,
    env: object,
    state_names: Sequence[str] | None,
    action_names: Sequence[str] | None,
) -> None:
    """Refuse names for sources that name their own variables (the models rely on them)."""
    given = [name for name, value in (("state_names", state_names), ("action_names", action_names))
             if value is not None]
    if given and source.kind != "gymnasium":
        physics = source.physics
        own = (
            f"states {tuple(physics.state_names)} and actions {tuple(physics.action_names)}"
            if physics is not None
            else f"states {source.benchmark.state_names}"
        )
        raise ValueError(
            f"{' and '.join(given)} only apply to gymnasium envs without gprl names; {env!r} "
            f"names its own {own}. Leave {' and '.join(given)} out."
        )


def _resolve_source(env: object, env_kwargs: dict[str, Any]) -> _Source:
    """Classify ``env`` by the registry's kind: pure physics, the IB, or a gymnasium env."""
    if isinstance(env, str):
        benchmark = get_benchmark(env, allow_import=True)  # a name the user typed
        if benchmark.kind == "industrial":
            return _Source("industrial", benchmark, env_kwargs=dict(env_kwargs))
        if benchmark.kind == "physics":
            return _Source("physics", benchmark, physics=benchmark.make_physics(**env_kwargs))
        made = gymnasium.make(benchmark.id, **env_kwargs)
        return _Source("gymnasium", benchmark, env=made, owned=True, env_kwargs=dict(env_kwargs))
    if env_kwargs:
        raise TypeError(
            f"constructor arguments {sorted(env_kwargs)} only apply when env is a gymnasium id; "
            f"got an instance {env!r} that is already built."
        )
    if isinstance(env, gymnasium.Env):
        unwrapped = env.unwrapped
        physics = getattr(unwrapped, "physics", None)
        if isinstance(physics, Physics) and callable(getattr(physics, "sample_initial", None)):
            return _Source("physics", physics=physics)
        from gprl.envs.industrial_benchmark import IndustrialBenchmarkEnv

        if isinstance(unwrapped, IndustrialBenchmarkEnv):
            raise TypeError(
                "an IndustrialBenchmarkEnv instance has one set point, but the data protocol "
                "spans several; pass the name 'industrial-benchmark' (with setpoints=...)."
            )
        return _Source("gymnasium", env=env)
    if isinstance(env, Physics):
        return _Source("physics", physics=env)
    raise TypeError(
        f"env must be a gymnasium id, a gymnasium.Env or a gprl Physics, got {type(env).__name__}."
    )
