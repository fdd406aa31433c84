"""Machinery shared by the benchmark envs, and the bridge to any other gymnasium env.

The CLS² benchmarks (mountain car, cart-pole) write their physics once and run it on
numpy arrays (the envs, data collection) and on torch tensors (world-model rollouts).
:func:`array_namespace` picks the handful of operations that differ between the two,
:func:`rk4` integrates an ODE written on tuples of arrays, and :class:`PhysicsEnv` turns
a :class:`~gprl.envs.physics.Physics` into a gymnasium env. :func:`box_action_bounds`
is how the rest of gprl asks any gymnasium env for its continuous action range.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from gprl.envs.physics import Array, Physics


@dataclass(frozen=True)
class ArrayNamespace:
    """The few array operations whose numpy and torch spellings differ."""

    name: str
    where: Callable[[Any, Any, Any], Any]
    sqrt: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    abs: Callable[[Any], Any]
    clip: Callable[[Any, float, float], Any]
    stack: Callable[[Sequence[Any]], Any]  # along a new last axis
    asarray: Callable[[Any, Any], Any]  # (value, like): value as an array of like's type

    def select(self, condition: Array, if_true: float, if_false: float, like: Array) -> Array:
        """``where`` for two scalars, with the dtype (and device) of ``like``."""
        return self.where(condition, self.asarray(if_true, like), self.asarray(if_false, like))


def _numpy_asarray(value: Any, like: np.ndarray) -> np.ndarray:
    dtype = like.dtype if like.dtype.kind == "f" else np.float64
    return np.asarray(value, dtype=dtype)


NUMPY = ArrayNamespace(
    name="numpy",
    where=np.where,
    sqrt=np.sqrt,
    sin=np.sin,
    cos=np.cos,
    abs=np.abs,
    clip=np.clip,
    stack=lambda arrays: np.stack(arrays, axis=-1),
    asarray=_numpy_asarray,
)


@functools.cache
def _torch_namespace() -> ArrayNamespace:
    import torch

    def asarray(value: Any, like: torch.Tensor) -> torch.Tensor:
        dtype = like.dtype if like.is_floating_point() else torch.float64
        return torch.as_tensor(value, dtype=dtype, device=like.device)

    return ArrayNamespace(
        name="torch",
        where=torch.where,
        sqrt=torch.sqrt,
        sin=torch.sin,
        cos=torch.cos,
        abs=torch.abs,
        clip=torch.clamp,
        stack=lambda arrays: torch.stack(list(arrays), dim=-1),
        asarray=asarray,
    )


def is_tensor(value: Any) -> bool:
    """Whether ``value`` is a torch tensor, without importing torch when it is not loaded."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(value, torch.Tensor)


def array_namespace(value: Any) -> ArrayNamespace:
    """Return the torch namespace for tensors and the numpy one for everything else."""
    return _torch_namespace() if is_tensor(value) else NUMPY


def as_state_array(state: Any) -> Array:
    """Return tensors unchanged and anything else as a float64 numpy array."""
    if is_tensor(state):
        return state
    array = np.asarray(state)
    return array if np.issubdtype(array.dtype, np.floating) else array.astype(np.float64)


def split_last_axis(array: Array, size: int, what: str) -> tuple[Array, ...]:
    """Return the columns ``array[..., i]`` after checking the last axis has ``size`` entries."""
    shape = tuple(array.shape)
    if len(shape) == 0 or shape[-1] != size:
        raise ValueError(
            f"{what} must have shape (..., {size}), got shape {shape}; "
            f"put the {size} components on the last axis."
        )
    return tuple(array[..., index] for index in range(size))


Variables = tuple[Array, ...]


def rk4(
    derivative: Callable[[Variables, Array], Variables],
    variables: Variables,
    control: Array,
    duration: float,
    n_substeps: int,
) -> Variables:
    """Integrate ``d variables / dt = derivative(variables, control)`` with classical RK4.

    ``control`` is held constant over all ``n_substeps`` substeps of ``duration / n_substeps``
    (a zero-order hold, as in CLS²). Written on tuples of arrays so that only arithmetic is
    used and numpy and torch share the code.
    """
    h = duration / n_substeps
    for _ in range(n_substeps):
        k1 = derivative(variables, control)
        k2 = derivative(tuple(v + 0.5 * h * k for v, k in zip(variables, k1)), control)
        k3 = derivative(tuple(v + 0.5 * h * k for v, k in zip(variables, k2)), control)
        k4 = derivative(tuple(v + h * k for v, k in zip(variables, k3)), control)
        variables = tuple(
            v + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d)
            for v, a, b, c, d in zip(variables, k1, k2, k3, k4)
        )
    return variables


def absorbing_step(physics: Physics, state: Any, action: Any) -> tuple[Array, Array, Array]:
    """The task layer every CLS² benchmark shares: clip, advance, freeze absorbed states.

    Returns ``(next_state, physics.reward(next_state), physics.terminal(next_state))``.
    """
    state = as_state_array(state)
    xp = array_namespace(state)
    action = xp.asarray(action, state)
    low = xp.asarray(physics.action_low, state)
    high = xp.asarray(physics.action_high, state)
    action = xp.where(action < low, low, xp.where(action > high, high, action))
    absorbed = physics.terminal(state)
    moved = physics.transition(state, action)
    next_state = xp.where(absorbed[..., None], state, moved)
    return next_state, physics.reward(next_state), physics.terminal(next_state)


# ----------------------------------------------------------------------------- validation


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a float after checking it is a finite number above zero."""
    number = check_finite(name, value)
    if number <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}.")
    return number


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float after checking it is a finite real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"{name} must be a real number, got {value!r} of type {type(value).__name__}."
        )
    number = float(value)
    if not np.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}.")
    return number


def check_count(name: str, value: Any, minimum: int = 1) -> int:
    """Return ``value`` as an int after checking it is an integer of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r} of type {type(value).__name__}.")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value!r}.")
    return int(value)


def check_discount(value: Any) -> float:
    """Return the discount ``gamma`` as a float after checking it lies in (0, 1]."""
    number = check_finite("gamma", value)
    if not 0.0 < number <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {value!r}.")
    return number


def check_sample_request(rng: Any, n: Any) -> int:
    """Validate the arguments of ``Physics.sample_initial``; return ``n`` as an int."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator, got {type(rng).__name__}; "
            "create one with numpy.random.default_rng(seed)."
        )
    return check_count("n", n, minimum=0)


def set_fields(instance: Any, values: dict[str, Any]) -> None:
    """Store normalised values on a frozen dataclass from its ``__post_init__``."""
    for name, value in values.items():
        object.__setattr__(instance, name, value)


def physics_from_kwargs(physics_class: type, kwargs: dict[str, Any]) -> Any:
    """Build ``physics_class(**kwargs)``, naming the accepted arguments when one is unknown."""
    accepted = [field.name for field in dataclasses.fields(physics_class)]
    unknown = sorted(set(kwargs) - set(accepted))
    if unknown:
        raise TypeError(
            f"unknown argument(s) {', '.join(map(repr, unknown))} for {physics_class.__name__}; "
            f"accepted: {', '.join(accepted)}, render_mode."
        )
    return physics_class(**kwargs)


# ----------------------------------------------------------------------------- gymnasium env


class PhysicsEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """A gymnasium env around a :class:`~gprl.envs.physics.Physics` (base of the CLS² envs).

    The env holds one float64 state and calls ``physics.step`` on it, so the env and every
    batched user of the physics agree exactly. An episode ends with ``terminated=True`` when
    the successor is absorbing (``info["absorbing_reward"]`` is what the frozen state would
    keep paying until the horizon) and with ``truncated=True`` after ``physics.horizon`` steps.
    """

    physics_class: ClassVar[type]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"], "render_fps": 20}

    def __init__(self, *, render_mode: str | None = None, **physics_kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}."
            )
        self.render_mode = render_mode
        self.physics = physics_from_kwargs(self.physics_class, physics_kwargs)
        n_states = len(self.physics.state_names)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n_states,), dtype=np.float64)
        self.action_space = spaces.Box(
            np.asarray(self.physics.action_low, dtype=np.float64),
            np.asarray(self.physics.action_high, dtype=np.float64),
            dtype=np.float64,
        )
        self._state: np.ndarray | None = None
        self._n_steps = 0

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.physics.state_names

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.physics.action_names

    @property
    def horizon(self) -> int:
        return self.physics.horizon

    @property
    def gamma(self) -> float:
        return self.physics.gamma

    def to_kwargs(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this env (``render_mode`` excluded)."""
        return self.physics.to_kwargs()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode from ``options["state"]`` or a draw from ``physics.sample_initial``."""
        super().reset(seed=seed)
        options = dict(options or {})
        state = options.pop("state", None)
        if options:
            raise ValueError(
                f"unknown reset option(s) {', '.join(map(repr, sorted(options)))}; "
                "the only option is 'state'."
            )
        if state is None:
            self._state = self.physics.sample_initial(self.np_random, 1)[0]
        else:
            self._state = self._check_state(state)
        self._n_steps = 0
        return self._state.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise ResetNeeded("call reset() before step().")
        next_state, reward, terminal = self.physics.step(self._state, self._check_action(action))
        self._state = np.asarray(next_state, dtype=np.float64)
        self._n_steps += 1
        terminated = bool(terminal)
        info: dict[str, Any] = {"absorbing_reward": float(reward)} if terminated else {}
        truncated = self._n_steps >= self.physics.horizon
        return self._state.copy(), float(reward), terminated, truncated, info

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        if self._state is None:
            return "(not reset)"
        values = ", ".join(f"{n}={v:+.4f}" for n, v in zip(self.physics.state_names, self._state))
        return f"step {self._n_steps}: {values}"

    def _check_state(self, state: Any) -> np.ndarray:
        array = np.array(state, dtype=np.float64)
        expected = (len(self.physics.state_names),)
        if array.shape != expected or not np.all(np.isfinite(array)):
            raise ValueError(
                f"options['state'] must be {expected[0]} finite numbers "
                f"{self.physics.state_names}, got {state!r}."
            )
        return array

    def _check_action(self, action: Any) -> np.ndarray:
        array = np.asarray(action, dtype=np.float64).reshape(-1)
        if array.shape != self.action_space.shape or not np.all(np.isfinite(array)):
            raise ValueError(
                f"action must be {self.action_space.shape[0]} finite number(s) "
                f"{self.physics.action_names}, got {action!r}."
            )
        return array


# ----------------------------------------------------------------------------- other envs


def box_action_bounds(env: gymnasium.Env | str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Return ``(low, high)`` of a gymnasium env's continuous action space, one float per dimension.

    gprl policies output real numbers, one equation per action dimension, and clip them to
    these bounds, so any env with a bounded one-dimensional ``Box`` action space can be used.

    Raises:
        TypeError: the action space is not a ``Box`` (e.g. ``Discrete``).
        ValueError: the ``Box`` is not one-dimensional or has infinite bounds.
    """
    if isinstance(env, str):
        from gprl.envs.registry import get_benchmark

        made = gymnasium.make(get_benchmark(env).id)
        try:
            return box_action_bounds(made)
        finally:
            made.close()
    space = getattr(env, "action_space", None)
    if not isinstance(space, spaces.Box):
        raise TypeError(
            f"gprl needs a continuous Box action space, got {space!r} for {env!r}. "
            "Wrap a discrete env in a gymnasium.ActionWrapper that maps a Box action "
            "to its discrete actions, or pick an env with continuous actions."
        )
    if len(space.shape) != 1:
        raise ValueError(
            f"gprl needs a one-dimensional Box action space, got shape {space.shape}; "
            "wrap the env in a gymnasium.ActionWrapper that reshapes a flat Box action."
        )
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(
            f"gprl clips actions to the action space, which must be bounded; got low={space.low}, "
            f"high={space.high}. Wrap the env in a gymnasium.ActionWrapper whose action_space "
            "is a bounded Box."
        )
    return tuple(float(v) for v in space.low), tuple(float(v) for v in space.high)
