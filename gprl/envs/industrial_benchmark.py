"""The Industrial Benchmark, wrapping the official ``industrial-benchmark-python`` package.

The physics is not reimplemented: :class:`IndustrialBenchmarkEnv` drives
``industrial_benchmark_python.IDS.IDS`` (docs/benchmarks.md §3). The package draws all its
noise through ``np.random`` of its ``IDS`` module, numpy's *global* legacy RNG, so each env
has its own legacy ``RandomState`` and, only while its IDS runs, points that module's ``np``
at a copy of numpy whose ``random`` is that generator: several envs side by side (and any
other user of ``np.random``) then leave each other's trajectories untouched, and the draws
are those the global RNG would make with the same seed. (Swapping the global RNG's state
instead cost ~225 µs per step, twice the package's own step.)
"""

from __future__ import annotations

import copy
import sys
import types
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from gprl.envs.generic import (
    Array,
    array_namespace,
    as_state_array,
    check_count,
    check_finite,
    split_last_axis,
)

IB_OBSERVATION_NAMES: tuple[str, ...] = ("p", "v", "g", "h", "f", "c")
IB_ACTION_NAMES: tuple[str, ...] = ("delta_v", "delta_g", "delta_h")
# The paper's normalisation of the policy inputs (Hein, Udluft & Runkler 2018, caption of
# Fig. 8): (mean, std) of p, v, g, h, f, c, "easily calculated from the training data set".
PAPER_INPUT_NORMALIZATION: dict[str, tuple[float, float]] = {
    "p": (55.0, 28.72), "v": (48.75, 12.31), "g": (50.53, 29.91),
    "h": (49.45, 29.22), "f": (37.51, 31.17), "c": (166.33, 139.44),
}
INSTALL_HINT = "pip install --no-deps industrial-benchmark-python==2.0"

# The package's own expression for the shift step: (sin 15° / 0.9) · 100 / gsScale, gsScale = 5.
_SHIFT_STEP = float((np.sin(15.0 / 180.0 * np.pi) / 0.9) * 100.0 / (2.0 * 1.5 + 100.0 * 0.02))
_GAIN_STEP = 10.0
_VELOCITY_STEP = 1.0
_FATIGUE_COST_WEIGHT = 3.0
_OBSERVATION_LOW = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -np.inf])
_OBSERVATION_HIGH = np.array([100.0, 100.0, 100.0, 100.0, np.inf, np.inf])
_SEED_BOUND = 2**32  # np.random.seed accepts [0, 2**32)


def apply_action_to_observation(observation: Array, action: Array) -> Array:
    """Return the observation with the package's effect of ``action`` on v, g and h applied.

    The steerings move deterministically: v += Δv, g += 10·Δg, h += 5.7515·Δh, each clipped
    to [0, 100] after clipping the action to [−1, 1]; p, f and c are returned unchanged
    (f and c are what the dynamics then recomputes). Shapes ``(..., 6)`` and ``(..., 3)``;
    numpy or torch. Matches ``IDS.addAction`` bit for bit.
    """
    observation = as_state_array(observation)
    xp = array_namespace(observation)
    setpoint, velocity, gain, shift, fatigue, consumption = split_last_axis(
        observation, 6, "observation"
    )
    delta = xp.clip(xp.asarray(action, observation), -1.0, 1.0)
    delta_v, delta_g, delta_h = split_last_axis(delta, 3, "action")
    return xp.stack(
        [
            setpoint,
            xp.clip(velocity + _VELOCITY_STEP * delta_v, 0.0, 100.0),
            xp.clip(gain + _GAIN_STEP * delta_g, 0.0, 100.0),
            xp.clip(shift + _SHIFT_STEP * delta_h, 0.0, 100.0),
            fatigue,
            consumption,
        ]
    )


def ib_reward(observation: Array) -> Array:
    """Return the IB reward −c − 3f of observations ``(..., 6)``; equals the package's reward."""
    observation = as_state_array(observation)
    fatigue, consumption = split_last_axis(observation, 6, "observation")[4:]
    return -consumption - _FATIGUE_COST_WEIGHT * fatigue


def _numpy_with_random(random: np.random.RandomState) -> types.ModuleType:
    """numpy as the package sees it, except that ``random`` is ``random``."""
    module = types.ModuleType("numpy")
    module.__dict__.update(np.__dict__)
    module.random = random  # type: ignore[attr-defined]
    return module


def load_ids_class() -> type:
    """Import ``IDS`` from the official package, after restoring the ``numpy.float`` it calls.

    ``IDS.updateFatigue`` calls ``np.float``, which numpy 1.24 removed; the alias is set back
    (to the builtin ``float``, what it always was) once, before any IDS exists.
    """
    if not hasattr(np, "float"):
        np.float = float  # type: ignore[attr-defined]
    try:
        from industrial_benchmark_python.IDS import IDS
    except ImportError as error:
        raise ImportError(
            f"the Industrial Benchmark needs the official package; install it with "
            f"`{INSTALL_HINT}` (the core class needs only numpy and scipy)."
        ) from error
    return IDS


@dataclass(frozen=True)
class IndustrialBenchmarkSnapshot:
    """The full Markov state of an :class:`IndustrialBenchmarkEnv`; opaque, pass it to ``restore``.

    Holds a private copy of the IDS, the state of the env's legacy RNG, the observation window
    and the step counter, so every ``restore`` continues exactly as the original would have.
    """

    settings: tuple[Any, ...]
    n_steps: int
    observation: np.ndarray = field(repr=False)
    ids: Any = field(repr=False)
    legacy_rng_state: dict[str, Any] = field(repr=False)
    window: np.ndarray | None = field(repr=False)


class IndustrialBenchmarkEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The Industrial Benchmark (Hein et al. 2017) through the official Python package.

    ## Description

    A partially observable, stochastic simulation of an industrial plant: three steerings
    (velocity v, gain g, shift h) are changed by bounded increments at every step, and the
    plant answers with fatigue f and consumption c that depend on hidden, delayed and
    heteroscedastic dynamics. GPRL learns from a window of past observations.

    ## Action Space

    ``Box(-1, 1, (3,), float64)``: (Δv, Δg, Δh); the package moves v by Δv, g by 10·Δg and
    h by 5.7515·Δh, each clipped to [0, 100] (see :func:`apply_action_to_observation`).

    ## Observation Space

    ``Box(float64)`` of (p, v, g, h, f, c): set point, the three steerings, fatigue,
    consumption. With ``history = H > 0`` the observation is the window of the last H
    observations, shape ``(H, 6)``, index 0 the newest; at reset the window is filled with
    the first observation.

    ## Rewards

    −c − 3f (the package's ``state["reward"]``, raw: not divided by 100). The paper reports
    the mean cost per step, −(sum of rewards) / T.

    ## Starting State

    The package's constructor state: v = g = h = 50 and one internal step, so f and c are
    real values. ``reset(seed=s)`` seeds ``self.np_random`` and draws the package seed
    (``inital_seed``) from it; ``reset(options={"ids_seed": k})`` uses ``k`` directly. The
    seed used is returned as ``info["ids_seed"]``. To start from a stored full state, use
    :meth:`restore`.

    ## Episode End

    Never terminated; truncated after ``horizon`` steps.

    ## Arguments

    * ``setpoint``: p in [0, 100] (the package's ``p``), default 50.
    * ``stationary_setpoint``: keep p fixed (default) or let the package drift it.
    * ``history``: H, 0 for single observations (default).
    * ``horizon``: steps per episode, default 100 (the paper's T).
    * ``render_mode``: must be ``None``.

    ## Version History

    * v0: initial version (gprl 0.1.0), ``industrial-benchmark-python==2.0``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    state_names: ClassVar[tuple[str, ...]] = IB_OBSERVATION_NAMES
    action_names: ClassVar[tuple[str, ...]] = IB_ACTION_NAMES
    action_low: ClassVar[tuple[float, ...]] = (-1.0, -1.0, -1.0)
    action_high: ClassVar[tuple[float, ...]] = (1.0, 1.0, 1.0)
    gamma: ClassVar[float] = 1.0

    def __init__(
        self,
        *,
        setpoint: float = 50,
        stationary_setpoint: bool = True,
        history: int = 0,
        horizon: int = 100,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(
                f"the Industrial Benchmark cannot render; got render_mode={render_mode!r}."
            )
        number = check_finite("setpoint", setpoint)
        if not 0.0 <= number <= 100.0:
            raise ValueError(f"setpoint must lie in [0, 100], got {setpoint!r}.")
        if not isinstance(stationary_setpoint, (bool, np.bool_)):
            raise TypeError(f"stationary_setpoint must be a bool, got {stationary_setpoint!r}.")
        self._ids_class = load_ids_class()
        self.setpoint = setpoint if isinstance(setpoint, int) else number
        self.stationary_setpoint = bool(stationary_setpoint)
        self.history = check_count("history", history, minimum=0)
        self.horizon = check_count("horizon", horizon)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float64)
        if self.history:
            low = np.tile(_OBSERVATION_LOW, (self.history, 1))
            high = np.tile(_OBSERVATION_HIGH, (self.history, 1))
        else:
            low, high = _OBSERVATION_LOW.copy(), _OBSERVATION_HIGH.copy()
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._ids: Any = None
        self._random = np.random.RandomState()  # seeded by each IDS constructor, as the global one was
        self._numpy = _numpy_with_random(self._random)
        self._window: np.ndarray | None = None
        self._n_steps = 0

    def to_kwargs(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this env (``render_mode`` excluded)."""
        return {
            "setpoint": self.setpoint,
            "stationary_setpoint": self.stationary_setpoint,
            "history": self.history,
            "horizon": self.horizon,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Build a fresh IDS seeded from ``self.np_random`` (or ``options["ids_seed"]``)."""
        super().reset(seed=seed)
        options = dict(options or {})
        ids_seed = options.pop("ids_seed", None)
        if options:
            raise ValueError(
                f"unknown reset option(s) {', '.join(map(repr, sorted(options)))}; "
                "the only option is 'ids_seed' (use restore() to start from a snapshot)."
            )
        if ids_seed is None:
            ids_seed = int(self.np_random.integers(_SEED_BOUND))
        else:
            ids_seed = check_count("options['ids_seed']", ids_seed, minimum=0)
            if ids_seed >= _SEED_BOUND:
                raise ValueError(f"options['ids_seed'] must be below 2**32, got {ids_seed}.")
        with self._own_randomness():
            # The constructor seeds "np.random" (this env's generator) and takes its first step with it.
            self._ids = self._ids_class(
                p=self.setpoint, stationary_p=self.stationary_setpoint, inital_seed=ids_seed
            )
        self._n_steps = 0
        observation = self._observation()
        if self.history:
            self._window = np.tile(observation, (self.history, 1))
        return self._current(observation), {"ids_seed": ids_seed}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ids is None:
            raise ResetNeeded("call reset() or restore() before step().")
        delta = np.asarray(action, dtype=np.float64).reshape(-1)
        if delta.shape != (3,) or not np.all(np.isfinite(delta)):
            raise ValueError(f"action must be 3 finite numbers {IB_ACTION_NAMES}, got {action!r}.")
        with self._own_randomness():
            self._ids.step(delta)
        self._n_steps += 1
        observation = self._observation()
        if self.history:
            self._window = np.concatenate([observation[None], self._window[:-1]])
        reward = float(self._ids.state["reward"])
        return self._current(observation), reward, False, self._n_steps >= self.horizon, {}

    def snapshot(self) -> IndustrialBenchmarkSnapshot:
        """Copy the full Markov state (IDS, its RNG state, window, step count) for ``restore``."""
        if self._ids is None:
            raise ResetNeeded("call reset() before snapshot().")
        return IndustrialBenchmarkSnapshot(
            settings=self._settings(),
            n_steps=self._n_steps,
            observation=self._current(self._observation()),
            ids=copy.deepcopy(self._ids),
            legacy_rng_state=self._random.get_state(legacy=False),
            window=None if self._window is None else self._window.copy(),
        )

    def restore(self, snapshot: IndustrialBenchmarkSnapshot) -> np.ndarray:
        """Continue from ``snapshot`` (any number of times, in any env with the same settings).

        Returns the observation at the snapshot, as ``reset`` would.
        """
        if not isinstance(snapshot, IndustrialBenchmarkSnapshot):
            raise TypeError(
                f"restore expects what snapshot() returned, got {type(snapshot).__name__}."
            )
        if snapshot.settings != self._settings():
            raise ValueError(
                f"the snapshot was taken with (setpoint, stationary_setpoint, history) = "
                f"{snapshot.settings}, this env has {self._settings()}; build a matching env."
            )
        self._ids = copy.deepcopy(snapshot.ids)
        self._random.set_state(copy.deepcopy(snapshot.legacy_rng_state))
        self._window = None if snapshot.window is None else snapshot.window.copy()
        self._n_steps = snapshot.n_steps
        return snapshot.observation.copy()

    @contextmanager
    def _own_randomness(self) -> Iterator[None]:
        """Let the package's ``np.random`` calls draw from this env's generator."""
        module = sys.modules[self._ids_class.__module__]
        module.np = self._numpy
        try:
            yield
        finally:
            module.np = np

    def _settings(self) -> tuple[Any, ...]:
        return (self.setpoint, self.stationary_setpoint, self.history)

    def _observation(self) -> np.ndarray:
        state = self._ids.state
        return np.array([state[name] for name in IB_OBSERVATION_NAMES], dtype=np.float64)

    def _current(self, observation: np.ndarray) -> np.ndarray:
        return self._window.copy() if self.history else observation
