"""Seconds to score a front on the real Industrial Benchmark, in one process and in several.

A front of ``--entries`` three-equation policies (default 50, random linear set-point
followers over lagged inputs) is scored by :func:`gprl.evaluate` from ``--starts`` branch
points (default 100) for T = 100 steps, once with ``workers=1`` and once with one worker
process per core; the two must give the same returns bit for bit. One JSON line::

    python benchmarks/ib_evaluation_speed.py
    python benchmarks/ib_evaluation_speed.py --entries 4 --starts 5   # seconds
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import gprl
from gprl.envs.industrial_benchmark import IB_OBSERVATION_NAMES
from gprl.policy import Policy
from gprl.threads import usable_cores


def random_front(n_entries: int, rng: np.random.Generator) -> gprl.ParetoFront:
    """Set-point followers with random gains and lags: distinct, cheap, and not all failing."""
    policies = []
    for _ in range(n_entries):
        lag_v, lag_g, lag_h = rng.integers(0, 30, size=3)
        gain = rng.uniform(0.01, 0.2, size=3)
        policies.append(Policy.from_strings(
            [f"{gain[0]:.4f} * (p_0 - v_{lag_v})", f"{gain[1]:.4f} * (p_0 - g_{lag_g})", f"tanh({gain[2]:.4f} * (p_0 - h_{lag_h}))"],
            IB_OBSERVATION_NAMES, action_low=-1.0, action_high=1.0, history=30))
    entries = tuple(gprl.FrontEntry(index + 1, float("nan"), policy) for index, policy in enumerate(policies))
    first = policies[0]
    return gprl.ParetoFront(entries, benchmark="gprl/IndustrialBenchmark-v0", variables=first.base_variable_names,
                            actions=first.action_names, action_low=first.action_low, action_high=first.action_high,
                            history=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--entries", type=int, default=50)
    parser.add_argument("--starts", type=int, default=100)
    arguments = parser.parse_args()
    front = random_front(arguments.entries, np.random.default_rng(0))
    seconds, scores = {}, {}
    for label, workers in (("sequential", 1), ("parallel", usable_cores())):
        started = time.perf_counter()
        # The IB always starts from branch points of its own data-generation runs (the protocol is moot).
        scores[label] = gprl.evaluate(front, "industrial-benchmark", n_start_states=arguments.starts,
                                      workers=workers, progress=False)
        seconds[label] = time.perf_counter() - started
    print(json.dumps({
        "record": "ib_front_evaluation", "entries": arguments.entries, "start_states": arguments.starts, "horizon": 100,
        "ib_steps": arguments.entries * arguments.starts * 100, "workers": usable_cores(),
        "sequential_seconds": seconds["sequential"], "parallel_seconds": seconds["parallel"],
        "speedup": seconds["sequential"] / seconds["parallel"],
        "identical": bool(np.array_equal(scores["sequential"]["real_return"], scores["parallel"]["real_return"])),
        "mean_cost_per_step": float(-scores["parallel"]["real_return"].mean()),
    }))


if __name__ == "__main__":
    main()
