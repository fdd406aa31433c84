"""Cart-pole balancing with CLS² physics and the GPRL task layer (docs/benchmarks.md §2)."""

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

FAILURE_REWARD = -1.0
OFF_TARGET_REWARD = -0.1
TARGET_REWARD = 0.0


@dataclass(frozen=True)
class CartPolePhysics:
    """Pure, batched cart-pole dynamics: frictionless Barto et al. (1983), RK4, failure absorbing.

    Attributes:
        force_scale: newtons per unit of action (F = 10·a by default).
        dt: seconds per control step (GPRL: 0.025); the force is held constant over it.
        n_substeps: RK4 substeps per control step (the CLS² default 10). [RECON]
        cart_mass, pole_mass: kg.
        pole_half_length: l, metres from the pivot to the pole's centre of mass.
        gravity: g in m/s².
        angle_limit, position_limit: failure when |θ| or |ρ| exceeds them.
        target_angle, target_position: reward 0 inside |θ| < target_angle and
            |ρ| < target_position, −0.1 elsewhere inside the limits, −1 once failed.
        horizon: the episode length T.
        gamma: the discount of the return the paper reports.
    """

    force_scale: float = 10.0
    dt: float = 0.025
    n_substeps: int = 10
    cart_mass: float = 1.0
    pole_mass: float = 0.1
    pole_half_length: float = 0.5
    gravity: float = 9.81
    angle_limit: float = 0.7
    position_limit: float = 2.4
    target_angle: float = 0.25
    target_position: float = 0.5
    horizon: int = 100
    gamma: float = 0.97

    benchmark: ClassVar[str] = "gprl/CartPole-v0"
    state_names: ClassVar[tuple[str, ...]] = ("theta", "theta_dot", "rho", "rho_dot")
    action_names: ClassVar[tuple[str, ...]] = ("force",)
    action_low: ClassVar[tuple[float, ...]] = (-1.0,)
    action_high: ClassVar[tuple[float, ...]] = (1.0,)
    #: No step rewards more: a rollout's return so far bounds its final return from above.
    max_reward: ClassVar[float] = TARGET_REWARD

    def __post_init__(self) -> None:
        values: dict[str, Any] = {
            name: check_positive(name, getattr(self, name))
            for name in (
                "force_scale",
                "dt",
                "cart_mass",
                "pole_mass",
                "pole_half_length",
                "angle_limit",
                "position_limit",
                "target_angle",
                "target_position",
            )
        }
        values["gravity"] = check_finite("gravity", self.gravity)
        if values["gravity"] < 0:
            raise ValueError(f"gravity must be non-negative, got {self.gravity!r}.")
        values["n_substeps"] = check_limit("substeps", check_count("n_substeps", self.n_substeps), "n_substeps")
        values["horizon"] = check_limit("horizon", check_count("horizon", self.horizon), "horizon")
        values["gamma"] = check_discount(self.gamma)
        pairs = (("target_angle", "angle_limit"), ("target_position", "position_limit"))
        for target, limit in pairs:
            if values[target] > values[limit]:
                raise ValueError(
                    f"{target} must not exceed {limit} ({values[limit]}), got {values[target]}."
                )
        set_fields(self, values)

    @property
    def initial_low(self) -> tuple[float, ...]:
        """Lower corner of the start distribution (θ₀, θ̇₀, ρ₀, ρ̇₀)."""
        return (-self.angle_limit, 0.0, -self.position_limit, 0.0)

    @property
    def initial_high(self) -> tuple[float, ...]:
        """Upper corner of the start distribution (θ₀, θ̇₀, ρ₀, ρ̇₀)."""
        return (self.angle_limit, 0.0, self.position_limit, 0.0)

    def derivative(self, variables: Variables, force: Array) -> Variables:
        """Time derivative of (θ, θ̇, ρ, ρ̇) under a horizontal ``force`` on the cart.

        Positive force accelerates the cart towards +ρ and tips the pole towards −θ (CLS²).
        """
        angle, angular_velocity, _, velocity = variables
        xp = array_namespace(angle)
        total_mass = self.cart_mass + self.pole_mass
        pole_moment = self.pole_mass * self.pole_half_length
        sin, cos = xp.sin(angle), xp.cos(angle)
        push = force + pole_moment * angular_velocity**2 * sin
        angular_acceleration = (total_mass * self.gravity * sin - cos * push) / (
            (4.0 / 3.0) * total_mass * self.pole_half_length - pole_moment * cos**2
        )
        acceleration = (push - pole_moment * angular_acceleration * cos) / total_mass
        return angular_velocity, angular_acceleration, velocity, acceleration

    def transition(self, state: Array, action: Array) -> Array:
        """Integrate one control step under force force_scale·a; no task layer."""
        state = as_state_array(state)
        xp = array_namespace(state)
        variables = split_last_axis(state, 4, "state")
        (push,) = split_last_axis(xp.asarray(action, state), 1, "action")
        force = self.force_scale * push
        return xp.stack(rk4(self.derivative, variables, force, self.dt, self.n_substeps))

    def reward(self, next_state: Array) -> Array:
        """−1 once failed, 0 near the centre with the pole up, −0.1 elsewhere."""
        return self.outcome(next_state)[0]

    def outcome(self, next_state: Array) -> tuple[Array, Array]:
        """``(reward(next_state), terminal(next_state))`` in one pass over the state.

        World models call this on every rollout step of policy search, so the absolute
        angle and position are computed once for both.
        """
        next_state = as_state_array(next_state)
        xp = array_namespace(next_state)
        angle, _, position, _ = split_last_axis(next_state, 4, "next_state")
        angle, position = xp.abs(angle), xp.abs(position)
        failed = (angle > self.angle_limit) | (position > self.position_limit)
        on_target = (angle < self.target_angle) & (position < self.target_position)
        inside = xp.select(on_target, TARGET_REWARD, OFF_TARGET_REWARD, next_state)
        return xp.where(failed, xp.asarray(FAILURE_REWARD, next_state), inside), failed

    def terminal(self, state: Array) -> Array:
        """Whether the pole or the cart is out of bounds (failure is absorbing)."""
        state = as_state_array(state)
        xp = array_namespace(state)
        angle, _, position, _ = split_last_axis(state, 4, "state")
        return (xp.abs(angle) > self.angle_limit) | (xp.abs(position) > self.position_limit)

    def step(self, state: Array, action: Array) -> tuple[Array, Array, Array]:
        """Clip the action to [−1, 1], advance non-absorbed states, freeze absorbed ones."""
        return absorbing_step(self, state, action)

    def sample_initial(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw θ₀ ~ U[−0.7, 0.7), then ρ₀ ~ U[−2.4, 2.4), velocities 0; shape ``(n, 4)``."""
        n = check_sample_request(rng, n)
        angle = rng.uniform(-self.angle_limit, self.angle_limit, size=n)
        position = rng.uniform(-self.position_limit, self.position_limit, size=n)
        zeros = np.zeros(n)
        return np.stack([angle, zeros, position, zeros], axis=-1)

    def to_kwargs(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class CartPoleEnv(PhysicsEnv):
    """Cart-pole balancing with continuous force and RK4 physics, as in GPRL (Hein et al. 2018).

    ## Description

    A pole is hinged on a cart that moves on a track; push the cart so that the pole stays up
    and the cart near the centre. Frictionless Barto–Sutton–Anderson equations with CLS²
    constants (m_c = 1, m_p = 0.1, l = 0.5, g = 9.81), 10 RK4 substeps per 0.025 s step.
    This is not gymnasium's ``CartPole-v1`` (discrete, Euler, other bounds and state order).

    ## Action Space

    ``Box(-1, 1, (1,), float64)``: a, clipped to [−1, 1]; the force is F = force_scale·a
    newtons (±10 N). Positive F pushes the cart towards +ρ and tips the pole towards −θ.

    ## Observation Space

    ``Box(-inf, inf, (4,), float64)``: (θ, θ̇, ρ, ρ̇), pole angle (0 = upright), angular
    velocity, cart position, cart velocity.

    ## Rewards

    0 when |θ| < 0.25 and |ρ| < 0.5, −0.1 elsewhere inside the bounds, −1 on and after
    failure. The paper's score is the discounted return with γ = 0.97 over T = 100 steps.

    ## Starting State

    θ₀ ~ U[−0.7, 0.7), ρ₀ ~ U[−2.4, 2.4), θ̇₀ = ρ̇₀ = 0; or
    ``reset(options={"state": (theta, theta_dot, rho, rho_dot)})``.

    ## Episode End

    Terminated when |θ| > 0.7 or |ρ| > 2.4; failure is absorbing, so every later reward
    would be ``info["absorbing_reward"]`` (−1). Truncated after ``horizon`` steps.

    ## Arguments

    Keyword arguments of :class:`CartPolePhysics` (``force_scale=10.0``, ``dt=0.025``,
    ``n_substeps=10``, ``cart_mass=1.0``, ``pole_mass=0.1``, ``pole_half_length=0.5``,
    ``gravity=9.81``, ``angle_limit=0.7``, ``position_limit=2.4``, ``target_angle=0.25``,
    ``target_position=0.5``, ``horizon=100``, ``gamma=0.97``) and ``render_mode``
    (``None`` or ``"ansi"``).

    ## Version History

    * v0: initial version (gprl 0.1.0).
    """

    physics_class = CartPolePhysics
    physics: CartPolePhysics
