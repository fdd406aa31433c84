"""The benchmark registry: the one place that knows what a benchmark id means.

A :class:`Benchmark` says everything the rest of gprl needs to know about a task: how its
data are collected, whether it has pure batched physics, its horizon T and discount γ, the
observation window (history) its policies read, whether its return is reported per step,
what reaching an absorbing state means, and which start-state protocols its evaluation
reports. Modules outside ``gprl.envs`` ask the registry (``get_benchmark(name).kind``,
``.absorbing``, ...) and never compare benchmark ids themselves.

Resolution never imports anything a name points to: a name read from a file (a front, a
data sidecar, model metadata) resolves only to a registered gprl benchmark or to an env
already registered with gymnasium. Only names a user types (``gprl run pkg.module:Env-v0``,
or ``allow_import=True`` in Python) may import the module that registers the env, as
``gymnasium.make`` would; a front file naming ``helpers:Zen-v0`` is refused instead of
running a ``helpers.py`` planted beside it.

Any other gymnasium env with a bounded ``Box`` action space gets an entry from its spec
(horizon = ``max_episode_steps``) and the user's settings (``horizon``, ``gamma``,
``state_names``): its reward and terminal flag are learned from data, its start states
come from the data or from ``env.reset``, and its evaluation steps the env itself.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from gprl.exceptions import UnknownNameError

Kind = Literal["physics", "industrial", "gymnasium"]
Absorbing = Literal["success", "failure"]

__all__ = [
    "Benchmark",
    "benchmark_names",
    "get_benchmark",
    "gymnasium_benchmark",
    "register_benchmark",
]


@dataclass(frozen=True)
class Benchmark:
    """What gprl knows about one task.

    Attributes:
        id: the gymnasium id (``"gprl/CartPole-v0"``).
        aliases: short names accepted everywhere (``"cart-pole"``).
        kind: ``"physics"`` (pure batched physics: exact data, model and evaluation),
            ``"industrial"`` (the official package, branched from data runs) or
            ``"gymnasium"`` (any other env, stepped through its API).
        horizon: the paper's T, or ``None`` where neither the env's spec nor the user says.
        gamma: the discount of the reported return, or ``None`` where the user must choose.
        history: observation-window length H that models and policies use (0: Markov).
        per_step: whether returns are mean rewards per step (the IB, as the paper reports).
        absorbing: what an absorbing state means for ``success_rate``: ``"success"`` (MC
            reaches the goal), ``"failure"`` (CPB falls) or ``None`` (no such state).
        reward: ``"known"`` (a reward function gprl has) or ``"learned"`` (from the data).
        world_model: the default world model's registered name.
        n_transitions: the data set size of the paper's protocol (or of gprl's default).
        evaluation_protocols: start-state protocols a run reports on the real task.
        state_names: observation names, where known before any data exists.
        action_names, action_low, action_high: the actions' names and bounds, where known
            before any data exists (data from other tools are checked against them).
        physics: factory of the pure physics (``kind="physics"`` only).
        input_normalizations: named ``{state: (mean, std)}`` constants a search may normalise
            policy inputs by (``GPRL(normalize_inputs=name)``), e.g. the paper's for the IB.
        paper_numbers: what Hein, Udluft & Runkler (2018) report for it, printed beside ours:
            ``nn_policy_penalty`` and ``nn_policy_complexity`` (its NN policy on the model),
            ``gprl_median_penalty`` and ``gprl_from_complexity`` (the GPRL median from that
            complexity on, where the paper states one).
        reference_policies: simple controllers a front is printed beside, by name, one
            front-format expression per action over the raw state variables.
    """

    id: str
    aliases: tuple[str, ...] = ()
    kind: Kind = "gymnasium"
    horizon: int | None = None
    gamma: float | None = None
    history: int = 0
    per_step: bool = False
    absorbing: Absorbing | None = None
    reward: Literal["known", "learned"] = "learned"
    world_model: str = "mlp"
    n_transitions: int = 10_000
    evaluation_protocols: tuple[str, ...] = ("initial", "data")
    state_names: tuple[str, ...] | None = None
    action_names: tuple[str, ...] | None = None
    action_low: tuple[float, ...] | None = None
    action_high: tuple[float, ...] | None = None
    physics: Callable[..., Any] | None = dataclasses.field(default=None, compare=False, repr=False)
    input_normalizations: Mapping[str, Mapping[str, tuple[float, float]]] = dataclasses.field(
        default_factory=dict, compare=False, repr=False)
    paper_numbers: Mapping[str, float] = dataclasses.field(default_factory=dict, compare=False, repr=False)
    reference_policies: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict, compare=False,
                                                                           repr=False)

    @property
    def name(self) -> str:
        """The shortest name: the first alias, else the id."""
        return self.aliases[0] if self.aliases else self.id

    @property
    def slug(self) -> str:
        """A file-name-safe name, for default output paths."""
        return self.name.replace("gprl/", "").replace("/", "-").replace(":", "-").lower()

    def make_physics(self, **kwargs: Any) -> Any:
        """Build the benchmark's pure physics with constructor ``kwargs``.

        Raises:
            UnknownNameError: the benchmark has no pure physics.
        """
        if self.physics is None:
            with_physics = [b.id for b in _REGISTRY.values() if b.physics is not None]
            reason = (
                "it is stochastic and partially observable, and runs only through its package "
                "(IndustrialBenchmarkEnv.snapshot()/restore() branch rollouts)"
                if self.kind == "industrial"
                else "it is a gymnasium env without gprl physics: learn a world model from its data"
            )
            raise UnknownNameError(
                f"{self.id} has no pure physics: {reason}. Physics exist for: "
                f"{', '.join(with_physics)}."
            )
        return self.physics(**kwargs)

    def checked_horizon(self, horizon: int | None = None) -> int:
        """``horizon`` if given, else the benchmark's; an error where neither is known."""
        value = horizon if horizon is not None else self.horizon
        if value is None:
            raise ValueError(
                f"{self.id} has no horizon: its gymnasium spec sets no max_episode_steps. "
                "Pass the rollout length T (horizon=... in Python, --horizon on the command line)."
            )
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"horizon must be a positive int, got {value!r}.")
        return value

    def checked_gamma(self, gamma: float | None = None) -> float:
        """``gamma`` if given, else the benchmark's; an error where neither is known."""
        value = gamma if gamma is not None else self.gamma
        if value is None:
            raise ValueError(
                f"{self.id} is not a gprl benchmark, so its discount is the user's choice: pass "
                "gamma=... in Python or --gamma on the command line (e.g. 0.99; 1.0 for an "
                "undiscounted return)."
            )
        if not 0.0 < float(value) <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {value!r}.")
        return float(value)

    def success_rate(self, absorbed_share: float) -> float:
        """The share of rollouts that succeeded, from the share that reached an absorbing state."""
        if self.absorbing == "success":
            return absorbed_share
        if self.absorbing == "failure":
            return 1.0 - absorbed_share
        return float("nan")


_REGISTRY: dict[str, Benchmark] = {}
_ALIASES: dict[str, str] = {}


def register_benchmark(benchmark: Benchmark) -> Benchmark:
    """Add ``benchmark`` to the registry (its id and aliases must be new); returns it."""
    taken = [name for name in (benchmark.id, *benchmark.aliases) if name in _REGISTRY or name in _ALIASES]
    if taken:
        raise ValueError(f"benchmark name(s) {', '.join(map(repr, taken))} are already registered.")
    _REGISTRY[benchmark.id] = benchmark
    for alias in benchmark.aliases:
        _ALIASES[alias] = benchmark.id
    return benchmark


def benchmark_names() -> tuple[str, ...]:
    """The registered gprl benchmark ids."""
    return tuple(_REGISTRY)


def get_benchmark(
    name: str | Benchmark,
    *,
    allow_import: bool = False,
    horizon: int | None = None,
    gamma: float | None = None,
    state_names: Sequence[str] | None = None,
) -> Benchmark:
    """Resolve a benchmark name: a gprl alias or id, or a gymnasium id.

    Args:
        allow_import: let ``"package.module:Env-v0"`` import ``package.module`` (which
            registers the env). Only for names a user typed; never for names from a file.
        horizon, gamma, state_names: settings of a gymnasium env that gprl does not know
            (they override its spec); refused for gprl benchmarks, whose settings are the
            paper's and change through their physics' constructor arguments.

    Raises:
        UnknownNameError: no such benchmark or env; the message suggests close names.
        TypeError: ``name`` is not a string.
    """
    if isinstance(name, Benchmark):
        return name
    if not isinstance(name, str):
        raise TypeError(f"a benchmark name must be a string, got {type(name).__name__}: {_short(name)}.")
    env_id = _ALIASES.get(name, name)
    if env_id in _REGISTRY:
        overrides = {k: v for k, v in (("horizon", horizon), ("gamma", gamma), ("state_names", state_names)) if v is not None}
        if overrides:
            raise ValueError(
                f"{env_id} is a gprl benchmark with the paper's settings; {', '.join(overrides)} "
                "only apply to other gymnasium envs (change the physics through env_kwargs instead)."
            )
        return _REGISTRY[env_id]
    name = _import_registering_module(name, allow_import)
    import gymnasium

    if name not in gymnasium.registry:
        raise UnknownNameError(
            f"no benchmark or gymnasium env named {_short(name)}.{_suggestion(name)} gprl benchmarks: "
            f"{', '.join(sorted(_ALIASES))} (or {', '.join(_REGISTRY)}); any registered "
            "gymnasium id with a Box action space also works (an env from your own package: "
            "pkg.module:Env-v0 on the command line imports pkg.module to register it)."
        )
    return gymnasium_benchmark(name, horizon=horizon, gamma=gamma, state_names=state_names)


def gymnasium_benchmark(
    env_id: str,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    state_names: Sequence[str] | None = None,
) -> Benchmark:
    """An entry for a registered gymnasium env from its spec and the user's settings."""
    import gymnasium

    spec = gymnasium.spec(env_id)
    return Benchmark(
        id=env_id,
        kind="gymnasium",
        horizon=horizon if horizon is not None else spec.max_episode_steps,
        gamma=gamma,
        state_names=tuple(state_names) if state_names is not None else None,
        n_transitions=10_000,
        evaluation_protocols=("initial",),  # gymnasium cannot start an episode in a given state
    )


def _import_registering_module(name: str, allow_import: bool) -> str:
    """Import the module of a ``"module:Env-v0"`` name (if allowed); returns the plain env id.

    Files then record the plain id, so reading them later never imports anything: a fresh
    process must be told the module again (``--env module:Env-v0``).
    """
    module, separator, env_id = name.partition(":")
    if not separator:
        return name
    if not allow_import:
        raise UnknownNameError(
            f"benchmark {_short(name)} names a module to import; gprl never imports what a file "
            "names. Import the module that registers the env yourself (or type the id on the "
            f"command line) and use the plain id {_short(env_id)}."
        )
    importlib.import_module(module)
    import gymnasium

    if env_id not in gymnasium.registry:
        raise UnknownNameError(
            f"importing {module!r} did not register a gymnasium env {env_id!r}.{_suggestion(env_id)}"
        )
    return env_id


def _suggestion(name: str) -> str:
    import gymnasium

    close = difflib.get_close_matches(name, [*_ALIASES, *gymnasium.registry], n=3, cutoff=0.6)
    return f" Did you mean {' or '.join(map(repr, close))}?" if close else ""


def _short(value: object, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _actions_of(source: Any) -> dict[str, tuple[Any, ...]]:
    """The action names and bounds a physics or env class declares, as registry fields."""
    return {key: tuple(getattr(source, key)) for key in ("action_names", "action_low", "action_high")}


def _register_builtins() -> None:
    from gprl.envs.cart_pole import CartPolePhysics
    from gprl.envs.industrial_benchmark import IB_OBSERVATION_NAMES, PAPER_INPUT_NORMALIZATION, IndustrialBenchmarkEnv
    from gprl.envs.mountain_car import MountainCarPhysics

    register_benchmark(Benchmark(
        id="gprl/MountainCar-v0", aliases=("mountain-car",), kind="physics",
        horizon=MountainCarPhysics.horizon, gamma=MountainCarPhysics.gamma, absorbing="success",
        reward="known", state_names=MountainCarPhysics.state_names, physics=MountainCarPhysics,
        **_actions_of(MountainCarPhysics),
        paper_numbers={"nn_policy_penalty": 41.0, "nn_policy_complexity": 1581, "gprl_median_penalty": 41.8,
                       "gprl_from_complexity": 5},
        reference_policies={"bang-bang": ("if(rho_dot > 0, 1, -1)",)},  # push the way the car moves
    ))
    register_benchmark(Benchmark(
        id="gprl/CartPole-v0", aliases=("cart-pole",), kind="physics",
        horizon=CartPolePhysics.horizon, gamma=CartPolePhysics.gamma, absorbing="failure",
        reward="known", state_names=CartPolePhysics.state_names, physics=CartPolePhysics,
        **_actions_of(CartPolePhysics),
        paper_numbers={"nn_policy_penalty": 27.1, "nn_policy_complexity": 2471, "gprl_median_penalty": 27.5,
                       "gprl_from_complexity": 13},
        # The discrete LQR gain of the linearised physics (Q = diag(10, 1, 1, 1), R = 1), clipped to the bounds.
        reference_policies={"saturated LQR": ("8.3385*theta + 2.1954*theta_dot + 0.737*rho + 1.2783*rho_dot",)},
    ))
    # The paper reports the IB's return as the mean reward per step over T = 100 (γ = 1).
    register_benchmark(Benchmark(
        id="gprl/IndustrialBenchmark-v0", aliases=("industrial-benchmark",),
        kind="industrial", horizon=100, gamma=1.0, history=30, per_step=True,
        reward="known", world_model="recurrent", n_transitions=100_000,
        evaluation_protocols=("data",), state_names=IB_OBSERVATION_NAMES, **_actions_of(IndustrialBenchmarkEnv),
        input_normalizations={"paper": PAPER_INPUT_NORMALIZATION},
        paper_numbers={"nn_policy_penalty": 165.5, "nn_policy_complexity": 43617},
    ))


_register_builtins()
