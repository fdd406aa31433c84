"""Mountain car on the CLS² hill, with the GPRL task layer (docs/benchmarks.md §1)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from gprl.envs.generic import (
    Array,
    PhysicsEnv,
    Variables,
    absorbing_step,
    array_namespace,
    as_state_array,
    check_count,
    check_discount,
    check_finite,
    check_positive,
    check_sample_request,
    rk4,
    set_fields,
    split_last_axis,
)
from gprl.limits import check_limit

START_POSITION_LOW = -1.2  # [GPRL] starts are U[-1.2, goal] x {0}


@dataclass(frozen=True)
class MountainCarPhysics:
    """Pure, batched mountain-car dynamics: the CLS² hill ODE, RK4, goal absorbing.

    Attributes:
        force_scale: κ, newtons per unit of action. 1 (the literal CLS² reading) reproduces
            the paper's returns; 5 reads the action as a fraction of the force limit. [RECON]
        force_limit: the CLS² clip on the force, in newtons (binds only when κ > 5).
        dt: seconds per control step; the force is held constant over it.
        n_substeps: RK4 substeps per control step.
        goal_position: the car is done (absorbing, reward 0) once ρ reaches this.
        left_boundary: when set, ρ below it is an absorbing failure (reward −1 until the
            horizon); off by default because the paper mentions no wall. [RECON]
        gravity: g in m/s².
        mass: car mass in kg.
        horizon: the episode length T.
        gamma: the discount of the return the paper reports.
    """

    force_scale: float = 1.0
    force_limit: float = 5.0
    dt: float = 0.05
    n_substeps: int = 10
    goal_position: float = 0.6
    left_boundary: float | None = None
    gravity: float = 9.81
    mass: float = 1.0
    horizon: int = 200
    gamma: float = 0.985

    benchmark: ClassVar[str] = "gprl/MountainCar-v0"
    state_names: ClassVar[tuple[str, ...]] = ("rho", "rho_dot")
    action_names: ClassVar[tuple[str, ...]] = ("force",)
    action_low: ClassVar[tuple[float, ...]] = (-1.0,)
    action_high: ClassVar[tuple[float, ...]] = (1.0,)
    #: No step rewards more (the goal's 0): a rollout's return so far bounds its final return.
    max_reward: ClassVar[float] = 0.0

    def __post_init__(self) -> None:
        values: dict[str, Any] = {
            "force_scale": check_positive("force_scale", self.force_scale),
            "force_limit": check_positive("force_limit", self.force_limit),
            "dt": check_positive("dt", self.dt),
            "n_substeps": check_limit("substeps", check_count("n_substeps", self.n_substeps), "n_substeps"),
            "goal_position": check_finite("goal_position", self.goal_position),
            "gravity": check_finite("gravity", self.gravity),
            "mass": check_positive("mass", self.mass),
            "horizon": check_limit("horizon", check_count("horizon", self.horizon), "horizon"),
            "gamma": check_discount(self.gamma),
        }
        if values["goal_position"] <= START_POSITION_LOW:
            raise ValueError(
                f"goal_position must lie above the lowest start position {START_POSITION_LOW}, "
                f"got {self.goal_position!r}."
            )
        if values["gravity"] < 0:
            raise ValueError(f"gravity must be non-negative, got {self.gravity!r}.")
        if self.left_boundary is not None:
            left = check_finite("left_boundary", self.left_boundary)
            if left >= values["goal_position"]:
                raise ValueError(
                    f"left_boundary must lie below goal_position ({values['goal_position']}), "
                    f"got {self.left_boundary!r}; pass None to disable it."
                )
            values["left_boundary"] = left
        set_fields(self, values)

    @property
    def initial_low(self) -> tuple[float, ...]:
        """Lower corner of the start distribution (ρ₀, ρ̇₀)."""
        return (START_POSITION_LOW, 0.0)

    @property
    def initial_high(self) -> tuple[float, ...]:
        """Upper corner of the start distribution (ρ₀, ρ̇₀)."""
        return (self.goal_position, 0.0)

    def hill_slope(self, position: Array) -> tuple[Array, Array]:
        """Return ``(H′(ρ), H″(ρ))`` of the track H(ρ) = ρ² + ρ (ρ < 0), ρ/√(1 + 5ρ²) (ρ ≥ 0)."""
        xp = array_namespace(position)
        left = position < 0
        scale = 1.0 + 5.0 * position * position
        right_slope = 1.0 / (scale * xp.sqrt(scale))  # (1 + 5ρ²)^(-3/2), cheaper than a power
        slope = xp.where(left, 2.0 * position + 1.0, right_slope)
        curvature = xp.where(left, 2.0, -15.0 * position * right_slope / scale)
        return slope, curvature

    def derivative(self, variables: Variables, force: Array) -> Variables:
        """Time derivative of (ρ, ρ̇) for a car pushed by ``force`` newtons along the track."""
        position, velocity = variables
        xp = array_namespace(position)
        slope, curvature = self.hill_slope(position)
        denominator = 1.0 + slope**2
        acceleration = (
            (force / self.mass) / xp.sqrt(denominator)
            - self.gravity * slope / denominator
            - velocity**2 * slope * curvature / denominator
        )
        return velocity, acceleration

    def transition(self, state: Array, action: Array) -> Array:
        """Integrate one control step under force clip(κ·a, ±force_limit); no task layer."""
        state = as_state_array(state)
        xp = array_namespace(state)
        position, velocity = split_last_axis(state, 2, "state")
        (push,) = split_last_axis(xp.asarray(action, state), 1, "action")
        force = xp.clip(self.force_scale * push, -self.force_limit, self.force_limit)
        return xp.stack(rk4(self.derivative, (position, velocity), force, self.dt, self.n_substeps))

    def reward(self, next_state: Array) -> Array:
        """0 once the goal is reached, −1 otherwise (also after a left-boundary failure)."""
        next_state = as_state_array(next_state)
        xp = array_namespace(next_state)
        position = split_last_axis(next_state, 2, "next_state")[0]
        return xp.select(position >= self.goal_position, 0.0, -1.0, next_state)

    def terminal(self, state: Array) -> Array:
        """Whether the car is at the goal (or, if enabled, beyond the left boundary)."""
        state = as_state_array(state)
        position = split_last_axis(state, 2, "state")[0]
        done = position >= self.goal_position
        if self.left_boundary is not None:
            done = done | (position < self.left_boundary)
        return done

    def step(self, state: Array, action: Array) -> tuple[Array, Array, Array]:
        """Clip the action to [−1, 1], advance non-absorbed states, freeze absorbed ones."""
        return absorbing_step(self, state, action)

    def sample_initial(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ρ₀ ~ U[−1.2, goal_position) with ρ̇₀ = 0, shape ``(n, 2)``."""
        n = check_sample_request(rng, n)
        position = rng.uniform(START_POSITION_LOW, self.goal_position, size=n)
        return np.stack([position, np.zeros(n)], axis=-1)

    def to_kwargs(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class MountainCarEnv(PhysicsEnv):
    """Mountain car with the CLS² hill and RK4 physics, as used by GPRL (Hein et al. 2018).

    ## Description

    An under-powered car in a valley must swing back and forth to reach the hill top at
    ρ = 0.6. The track height is H(ρ) = ρ² + ρ left of 0 and ρ/√(1 + 5ρ²) right of it; the
    car follows ρ̈ = (F/m)/√D − g·H′/D − ρ̇²·H′·H″/D with D = 1 + H′², integrated with 10
    RK4 substeps per 0.05 s step. This is not gymnasium's ``MountainCarContinuous``.

    ## Action Space

    ``Box(-1, 1, (1,), float64)``: the push a, clipped to [−1, 1]; the force is
    F = clip(force_scale·a, ±force_limit) newtons.

    ## Observation Space

    ``Box(-inf, inf, (2,), float64)``: (ρ, ρ̇), position and velocity. The track has no wall.

    ## Rewards

    −1 per step until the successor reaches the goal, then 0. The paper's score is the
    discounted return with γ = 0.985 over T = 200 steps (range [−63.2, 0]).

    ## Starting State

    ρ₀ ~ U[−1.2, 0.6), ρ̇₀ = 0; or ``reset(options={"state": (rho, rho_dot)})``.

    ## Episode End

    Terminated when ρ ≥ goal_position (or ρ < left_boundary when enabled); the goal is
    absorbing, so every later reward would be ``info["absorbing_reward"]`` (0). Truncated
    after ``horizon`` steps.

    ## Arguments

    Keyword arguments of :class:`MountainCarPhysics` (``force_scale=1.0``, ``force_limit=5.0``,
    ``dt=0.05``, ``n_substeps=10``, ``goal_position=0.6``, ``left_boundary=None``,
    ``gravity=9.81``, ``mass=1.0``, ``horizon=200``, ``gamma=0.985``) and
    ``render_mode`` (``None`` or ``"ansi"``)::

        gymnasium.make("gprl/MountainCar-v0", force_scale=5.0)

    ## Version History

    * v0: initial version (gprl 0.1.0).
    """

    physics_class = MountainCarPhysics
    physics: MountainCarPhysics
