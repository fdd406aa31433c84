"""The data protocols: how each kind of source is stepped under random actions and recorded.

:func:`~gprl.data.collect.collect_transitions` decides what to collect from; this module
does the collecting, one function per kind of source (docs/benchmarks.md §5, docs/data-protocols.md):

* Pure physics (mountain car, cart-pole): all episodes at once in the batched physics, from
  its start distribution (MC: ρ₀ ~ U[−1.2, 0.6], ρ̇₀ = 0; CPB: docs/benchmarks.md §2.6), 100 trajectories
  of 100 steps, 10,000 transitions.
* Industrial Benchmark: one instance per episode from the constructor's state, episodes
  cycling the set points 10, 20, …, 100, trajectories of 1,000 steps, 100,000 transitions.
* Any other gymnasium env with a ``Box`` action space: episodes from ``env.reset(seed=...)``
  until terminated, truncated or ``episode_length``.

Actions are i.i.d. uniform in the action bounds, or with ``action_process="random_walk"``
``a[0] ~ U[low, high]``, ``a[t+1] = clip(a[t] + N(0, σ²), low, high)`` with
``σ = action_step_std · (high − low) / 2`` (0.1 for actions in [−1, 1]).

The order of the random draws is part of the protocol: the same seed must give the same
data in every gprl version, so a change here changes every published number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import pandas as pd

from gprl.data import validation
from gprl.data.transitions import Transitions
from gprl.envs.physics import Physics
from gprl.progress import ProgressBar

ACTION_PROCESSES = ("iid", "random_walk")


class _ActionSequence:
    """Draws whole action sequences, i.i.d. uniform or a clipped Gaussian random walk."""

    def __init__(
        self,
        low: Sequence[float],
        high: Sequence[float],
        process: str,
        step_std: float,
        rng: np.random.Generator,
    ) -> None:
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.process = process
        self.step_std = step_std * (self.high - self.low) / 2.0
        self.rng = rng

    def draw(self, n_steps: int, batch: int) -> np.ndarray:
        """Actions of shape ``(n_steps, batch, n_actions)``."""
        shape = (n_steps, batch, self.low.size)
        if self.process == "iid":
            return self.rng.uniform(self.low, self.high, size=shape)
        actions = np.empty(shape)
        actions[0] = self.rng.uniform(self.low, self.high, size=shape[1:])
        increments = self.rng.normal(0.0, 1.0, size=(n_steps - 1, *shape[1:])) * self.step_std
        for step in range(1, n_steps):
            actions[step] = np.clip(actions[step - 1] + increments[step - 1], self.low, self.high)
        return actions


def collect_from_physics(
    physics: Physics,
    n_transitions: int,
    episode_length: int,
    *,
    action_process: str,
    action_step_std: float,
    rng: np.random.Generator,
) -> Transitions:
    """All episodes at once: the physics is batched and already applies the absorbing freeze."""
    n_episodes = math.ceil(n_transitions / episode_length)
    state = np.asarray(physics.sample_initial(rng, n_episodes), dtype=np.float64)
    sampler = _ActionSequence(
        physics.action_low, physics.action_high, action_process, action_step_std, rng
    )
    actions = sampler.draw(episode_length, n_episodes)
    states = np.empty((episode_length, *state.shape))
    next_states = np.empty_like(states)
    rewards = np.empty((episode_length, n_episodes))
    terminals = np.empty((episode_length, n_episodes), dtype=bool)
    for step in range(episode_length):
        states[step] = state
        state, rewards[step], terminals[step] = physics.step(state, actions[step])
        state = np.asarray(state, dtype=np.float64)
        next_states[step] = state

    def episode_major(array: np.ndarray) -> np.ndarray:
        return np.swapaxes(array, 0, 1).reshape(n_episodes * episode_length, *array.shape[2:])[
            :n_transitions
        ]

    episode_ids, steps = np.divmod(
        np.arange(n_episodes * episode_length)[:n_transitions], episode_length
    )
    frame = _build_frame(
        physics.state_names,
        physics.action_names,
        episode_ids,
        steps,
        episode_major(states),
        episode_major(actions),
        episode_major(rewards),
        episode_major(next_states),
        episode_major(terminals),
    )
    return Transitions(
        frame=frame,
        state_names=tuple(physics.state_names),
        action_names=tuple(physics.action_names),
        action_low=tuple(physics.action_low),
        action_high=tuple(physics.action_high),
        benchmark=physics.benchmark,
        env_kwargs=physics.to_kwargs(),
    )


def collect_industrial_benchmark(
    benchmark_id: str,
    env_kwargs: dict[str, Any],
    setpoints: Sequence[float],
    n_transitions: int,
    episode_length: int,
    *,
    progress: bool | None,
    action_process: str,
    action_step_std: float,
    rng: np.random.Generator,
) -> Transitions:
    """One IB instance per episode, from the constructor's state; episodes cycle the set points."""
    from gprl.envs.industrial_benchmark import (
        IB_ACTION_NAMES,
        IB_OBSERVATION_NAMES,
        IndustrialBenchmarkEnv,
    )

    if "setpoint" in env_kwargs:
        raise TypeError(
            "pass set points as setpoints=[...], not setpoint=..., for data collection."
        )
    sampler = _ActionSequence((-1.0,) * 3, (1.0,) * 3, action_process, action_step_std, rng)
    recorder = _Recorder()
    n_episodes = math.ceil(n_transitions / episode_length)
    with ProgressBar(progress, total=n_transitions, description="Industrial Benchmark", unit="transition") as bar:
        for episode in range(n_episodes):
            # Data episodes run past the env's horizon T; its truncation flag is ignored here.
            env = IndustrialBenchmarkEnv(setpoint=setpoints[episode % len(setpoints)], **env_kwargs)
            observation, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
            length = min(episode_length, n_transitions - episode * episode_length)
            for step, action in enumerate(sampler.draw(length, 1)[:, 0]):
                next_observation, reward, terminated, truncated, _ = env.step(action)
                recorder.add(
                    episode, step, observation, action, reward, next_observation, terminated
                )
                observation = next_observation
            env.close()
            bar.update(length)
    return recorder.transitions(
        IB_OBSERVATION_NAMES,
        IB_ACTION_NAMES,
        (-1.0,) * 3,
        (1.0,) * 3,
        benchmark_id,
        env_kwargs,
    )


def collect_from_gymnasium(
    env: gymnasium.Env,
    env_kwargs: dict[str, Any],
    n_transitions: int,
    episode_length: int,
    *,
    progress: bool | None,
    action_process: str,
    action_step_std: float,
    rng: np.random.Generator,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
) -> Transitions:
    """Episodes of uniform random actions until terminated, truncated or ``episode_length``.

    States are named ``x0, x1, ...`` and actions ``a0, ...`` unless ``state_names`` and
    ``action_names`` say otherwise (a flattened observation has one name per element).
    """
    from gprl.envs.generic import box_action_bounds

    low, high = box_action_bounds(env)
    observation_space = env.observation_space
    if not isinstance(observation_space, gymnasium.spaces.Box):
        raise TypeError(
            f"gprl needs a Box observation space, got {observation_space!r} for {env!r}."
        )
    n_states = int(np.prod(observation_space.shape))
    state_names = variable_names("state_names", state_names, n_states, "x", env)
    action_names = variable_names("action_names", action_names, len(low), "a", env)
    sampler = _ActionSequence(low, high, action_process, action_step_std, rng)
    action_dtype = env.action_space.dtype
    recorder = _Recorder()
    episode = 0
    spec = getattr(env, "spec", None)
    with ProgressBar(progress, total=n_transitions, description=getattr(spec, "id", "env"), unit="transition") as bar:
        while len(recorder) < n_transitions:
            observation, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
            length = min(episode_length, n_transitions - len(recorder))
            for step, action in enumerate(sampler.draw(length, 1)[:, 0]):
                next_observation, reward, terminated, truncated, _ = env.step(
                    action.astype(action_dtype)
                )
                recorder.add(
                    episode, step, observation, action, reward, next_observation, terminated
                )
                bar.update(1)
                observation = next_observation
                if terminated or truncated:
                    break
            episode += 1
    return recorder.transitions(
        state_names,
        action_names,
        low,
        high,
        getattr(spec, "id", None),
        env_kwargs,
    )


def variable_names(
    kind: str, names: Sequence[str] | None, count: int, prefix: str, env: object
) -> tuple[str, ...]:
    """``names`` checked against the env's ``count`` variables, or ``<prefix>0, <prefix>1, ...``.

    Policies are equations in these names, so each must be usable as a variable there: an
    identifier that is neither a Python keyword nor a word of the policy grammar.
    """
    if names is None:
        return tuple(f"{prefix}{index}" for index in range(count))
    from gprl.expressions.names import RESERVED_WORDS, is_valid_variable_name

    if isinstance(names, str) or not isinstance(names, Sequence):
        raise TypeError(
            f"{kind} must be a sequence of strings, got {names!r}; write e.g. "
            f"{kind}=({', '.join(repr(f'{prefix}{index}') for index in range(count))})."
        )
    names = tuple(names)
    if len(names) != count:
        raise ValueError(
            f"{kind} must name all {count} variables of {env!r}, got {len(names)}: {names!r}."
        )
    invalid = [name for name in names if not is_valid_variable_name(name)]
    if invalid:
        raise ValueError(
            f"{kind} must be identifiers usable in a policy expression (letters, digits and "
            f"underscores, not starting with a digit; no Python keyword and none of "
            f"{', '.join(sorted(RESERVED_WORDS))}), got {invalid!r} in {names!r}; rename "
            "them, e.g. 'cos_theta' for 'cos(theta)'."
        )
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"{kind} must be unique, got {duplicates} more than once in {names!r}.")
    return names


class _Recorder:
    """Accumulates transitions from a stepped env, one row at a time."""

    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []

    def __len__(self) -> int:
        return len(self.rows)

    def add(
        self,
        episode: int,
        step: int,
        state: Any,
        action: Any,
        reward: Any,
        next_state: Any,
        terminal: Any,
    ) -> None:
        self.rows.append((episode, step, state, action, reward, next_state, terminal))

    def transitions(
        self,
        state_names: Sequence[str],
        action_names: Sequence[str],
        low: Sequence[float],
        high: Sequence[float],
        benchmark: str | None,
        env_kwargs: dict[str, Any],
    ) -> Transitions:
        episodes, steps, states, actions, rewards, next_states, terminals = zip(*self.rows)
        as_matrix = lambda values: np.asarray(values, dtype=np.float64).reshape(
            len(self.rows), -1
        )  # noqa: E731
        frame = _build_frame(
            state_names,
            action_names,
            np.asarray(episodes),
            np.asarray(steps),
            as_matrix(states),
            as_matrix(actions),
            np.asarray(rewards, dtype=np.float64),
            as_matrix(next_states),
            np.asarray(terminals, dtype=bool),
        )
        return Transitions(
            frame,
            tuple(state_names),
            tuple(action_names),
            tuple(low),
            tuple(high),
            benchmark,
            env_kwargs,
        )


def _build_frame(
    state_names: Sequence[str],
    action_names: Sequence[str],
    episodes: np.ndarray,
    steps: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_states: np.ndarray,
    terminals: np.ndarray,
) -> pd.DataFrame:
    columns: dict[str, np.ndarray] = {
        validation.EPISODE: episodes.astype(np.int64),
        validation.STEP: steps.astype(np.int64),
    }
    columns.update(zip(validation.state_columns(state_names), states.T.astype(np.float64)))
    columns.update(zip(validation.action_columns(action_names), actions.T.astype(np.float64)))
    columns[validation.REWARD] = rewards.astype(np.float64)
    columns.update(
        zip(validation.next_state_columns(state_names), next_states.T.astype(np.float64))
    )
    columns[validation.TERMINAL] = terminals.astype(bool)
    return pd.DataFrame(columns)


