"""Benchmark environments and the benchmark registry.

``gprl/MountainCar-v0`` and ``gprl/CartPole-v0`` follow the CLS² physics of the GPRL paper
and have a pure, batched :class:`~gprl.envs.physics.Physics`; ``gprl/IndustrialBenchmark-v0``
wraps the official package. All three are registered with gymnasium on import. What a
benchmark id means (physics, horizon, discount, history, data protocol, what success is) is
answered by :func:`get_benchmark` in :mod:`gprl.envs.registry`, the only place ids are
compared. Any other gymnasium env with a bounded ``Box`` action space works too.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from gprl.envs.cart_pole import CartPoleEnv, CartPolePhysics
from gprl.envs.generic import box_action_bounds
from gprl.envs.industrial_benchmark import (
    IB_ACTION_NAMES,
    IB_OBSERVATION_NAMES,
    IndustrialBenchmarkEnv,
    IndustrialBenchmarkSnapshot,
    apply_action_to_observation,
    ib_reward,
)
from gprl.envs.mountain_car import MountainCarEnv, MountainCarPhysics
from gprl.envs.physics import Physics
from gprl.envs.registry import Benchmark, benchmark_names, get_benchmark, register_benchmark

__all__ = [
    "IB_ACTION_NAMES",
    "IB_OBSERVATION_NAMES",
    "Benchmark",
    "CartPoleEnv",
    "CartPolePhysics",
    "IndustrialBenchmarkEnv",
    "IndustrialBenchmarkSnapshot",
    "MountainCarEnv",
    "MountainCarPhysics",
    "Physics",
    "apply_action_to_observation",
    "benchmark_names",
    "box_action_bounds",
    "get_benchmark",
    "ib_reward",
    "make_physics",
    "register_benchmark",
]

_ENTRY_POINTS = {
    "gprl/MountainCar-v0": "gprl.envs.mountain_car:MountainCarEnv",
    "gprl/CartPole-v0": "gprl.envs.cart_pole:CartPoleEnv",
    "gprl/IndustrialBenchmark-v0": "gprl.envs.industrial_benchmark:IndustrialBenchmarkEnv",
}


def _register_with_gymnasium() -> None:
    # The envs truncate themselves at their horizon, so gymnasium adds no TimeLimit.
    for env_id, entry_point in _ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_with_gymnasium()


def make_physics(benchmark: str | Benchmark, **kwargs: Any) -> Physics:
    """The pure physics of a gprl benchmark (id or alias) with constructor ``kwargs``.

    Raises:
        UnknownNameError: no such benchmark, or one without pure physics.
    """
    return get_benchmark(benchmark).make_physics(**kwargs)
