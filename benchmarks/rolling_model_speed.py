"""Seconds per 10^6 rows of the rolling IB model's step: the compiled kernel against torch.

Both backends step the same model (``with_kernel_backend``) on the same ``--rows`` model
states, built from real IB windows, under uniform random actions; they are timed in
alternating rounds, so that a slow spell of the machine hits both, and each reports its best
round. Beside them, what the torch step pays for its result tensor alone: a fresh
``torch.empty_like`` of the states filled with a copy of them (page faults, then every number
read and written once; the compiled step allocates through numpy, on huge pages, and pays
about a quarter of that). FLOPs per row are counted from the layer sizes
(:attr:`RollingWorldModel.flops_per_row <gprl.models.rolling.RollingWorldModel.flops_per_row>`).
One JSON line::

    python benchmarks/rolling_model_speed.py                      # a briefly trained model
    python benchmarks/rolling_model_speed.py --model runs/ib-paper/model --rounds 5
    python benchmarks/rolling_model_speed.py --rows 100000 --rounds 2   # seconds
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from typing import Any

import numpy as np
import torch

from gprl.data import collect_transitions
from gprl.models import load_model
from gprl.models.rolling import RollingWorldModel
from gprl.threads import kernel_threads


def model_and_windows(directory: str | None) -> tuple[RollingWorldModel, np.ndarray]:
    """A saved rolling model, or one trained for an epoch (the step's cost does not depend on
    training), and real IB observation windows to start from."""
    data = collect_transitions("gprl/IndustrialBenchmark-v0", 3000, seed=0, episode_length=300,
                               setpoints=(30, 60, 90), progress=False)
    if directory is None:
        model = RollingWorldModel(max_epochs=1, seed=0, progress=False).fit(data)
    else:
        model = load_model(directory)
        if not isinstance(model, RollingWorldModel):
            raise ValueError(f"{directory} holds a {type(model).__name__}, not a rolling model.")
    return model, data.history_windows(model.history)


def _seconds(call: Any) -> float:
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="a saved rolling model's directory (default: train one)")
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--rounds", type=int, default=3)
    arguments = parser.parse_args()
    model, windows = model_and_windows(arguments.model)
    rng = np.random.default_rng(0)
    chosen = torch.as_tensor(windows[rng.integers(len(windows), size=arguments.rows)], dtype=torch.float32)
    states = model.rollout_states(chosen)
    actions = torch.as_tensor(rng.uniform(-1.0, 1.0, (arguments.rows, 3)), dtype=torch.float32)
    twins = {backend: model.with_kernel_backend(backend) for backend in ("compiled", "torch")}
    for twin in twins.values():
        twin.step(states[:1000], actions[:1000])  # compile (or load from numba's cache), start the threads
    times: dict[str, list[float]] = {backend: [] for backend in twins}
    floor: list[float] = []
    for _ in range(arguments.rounds):
        for backend, twin in twins.items():
            times[backend].append(_seconds(lambda: twin.step(states, actions)))
        floor.append(_seconds(lambda: torch.empty_like(states).copy_(states)))
    per_million = 1e6 / arguments.rows
    best = {backend: min(seconds) * per_million for backend, seconds in times.items()}
    flops = model.flops_per_row
    print(json.dumps({
        "record": "rolling_model_step", "rows": arguments.rows, "rounds": arguments.rounds,
        "model": arguments.model or "trained for 1 epoch on 3,000 transitions",
        "history": model.history, "hidden_size": model.hidden_size, "head_size": model.head_size,
        "compiled_seconds_per_million_rows": best["compiled"], "torch_seconds_per_million_rows": best["torch"],
        "speedup": best["torch"] / best["compiled"],
        "round_speedups": [t / c for t, c in zip(times["torch"], times["compiled"])],
        "median_compiled_seconds_per_million_rows": statistics.median(times["compiled"]) * per_million,
        "median_torch_seconds_per_million_rows": statistics.median(times["torch"]) * per_million,
        "new_tensor_copy_seconds_per_million_rows": min(floor) * per_million,
        "state_bytes_per_row": 4 * model.state_width,
        "flops_per_row": flops,
        "compiled_gflops": flops * 1e6 / best["compiled"] / 1e9, "torch_gflops": flops * 1e6 / best["torch"] / 1e9,
        "torch_threads": torch.get_num_threads(), "kernel_threads": kernel_threads(),
        "machine": platform.processor() or platform.machine(),
    }))


if __name__ == "__main__":
    main()
