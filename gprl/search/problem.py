"""What a run optimises, worked out from the data and the settings before the first generation.

The benchmark the data name (if any) and its physics, the return's horizon T, discount γ and
per-step averaging, and the primitive set. Data from a user's plant name no benchmark, so
their return settings must be given explicitly: there is no silent default.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from gprl import plugins
from gprl.gp.primitive_set import PolicyPrimitiveSet, default_primitive_set

if TYPE_CHECKING:
    from gprl.search.estimator import GPRL

__all__ = ["benchmark_of", "physics_for", "primitive_set_for", "return_settings"]

PrimitiveSetFactory = Callable[[Sequence[str]], PolicyPrimitiveSet]


def benchmark_of(transitions: Any) -> Any:
    """The registry entry of the data's benchmark, or None for data that names none."""
    from gprl.envs.registry import get_benchmark

    name = getattr(transitions, "benchmark", None)
    return None if name is None else get_benchmark(name)


def physics_for(benchmark: Any, transitions: Any) -> Any:
    """The benchmark's pure physics where it has one (start states and the return's T and γ)."""
    if benchmark is None or benchmark.physics is None:
        return None
    return benchmark.make_physics(**(getattr(transitions, "env_kwargs", None) or {}))


def return_settings(search: GPRL, benchmark: Any, physics: Any, history: int) -> tuple[int, float, bool]:
    """T, γ and per-step from the search's settings, else the physics', else the registry's.

    Data that name no benchmark (a user's plant) need ``horizon`` and ``gamma`` (or
    ``quality``) explicitly: there is no silent default.
    """
    horizon = search.horizon or getattr(physics, "horizon", None)
    if horizon is None:
        if benchmark is None:
            raise ValueError(
                "the data name no benchmark, so the rollout length is unknown: pass horizon=... "
                "(the paper's T) to GPRL, or --horizon on the command line."
            )
        horizon = benchmark.checked_horizon()
    if search.gamma is not None or search.quality is not None:
        gamma = search.gamma if search.gamma is not None else search.quality ** (1.0 / (horizon - 1))
    elif physics is not None:
        gamma = physics.gamma
    elif benchmark is None:
        raise ValueError(
            "the data name no benchmark, so the discount is unknown: pass gamma=... (or quality=...) "
            "to GPRL, or --gamma on the command line."
        )
    else:
        gamma = benchmark.checked_gamma()
    if search.per_step is not None:
        per_step = search.per_step
    else:
        per_step = benchmark.per_step if benchmark is not None else history > 0
    return int(horizon), float(gamma), bool(per_step)


def primitive_set_for(choice: str | PrimitiveSetFactory, variables: Sequence[str]) -> PolicyPrimitiveSet:
    """The primitive set of ``GPRL(primitives=...)``: ``"default"``, a registered name or a factory.

    Raises:
        UnknownNameError: no primitive set of that name in ``gprl.primitives``.
        PluginError: the registered object fails to import or is not callable.
        TypeError: ``choice`` is none of the three, or the factory returns no primitive set.
    """
    if choice == "default":
        return default_primitive_set(variables)
    if isinstance(choice, str):
        factory = plugins.load("gprl.primitives", choice, check=_factory_problem)
    elif callable(choice):
        factory = choice
    else:
        raise TypeError(
            f"primitives must be 'default', a name registered in 'gprl.primitives' ({', '.join(plugins.available('gprl.primitives'))}) "
            f"or a factory f(variable_names) -> PolicyPrimitiveSet, got {choice!r}."
        )
    primitive_set = factory(variables)
    if not isinstance(primitive_set, PolicyPrimitiveSet):
        raise TypeError(
            f"the primitive-set factory {choice!r} returned {type(primitive_set).__name__} {primitive_set!r}; "
            f"it must return a gprl.gp.PolicyPrimitiveSet over the variables it is given, "
            f"e.g. gprl.gp.default_primitive_set(variable_names) with primitives added."
        )
    return primitive_set


def _factory_problem(loaded: object) -> str | None:
    if not callable(loaded):
        return f"expected a function f(variable_names) -> PolicyPrimitiveSet, got {type(loaded).__name__} {loaded!r}"
    return None
