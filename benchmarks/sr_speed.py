"""Seconds per generation of symbolic regression: gprl.SymbolicRegressor against pyoperon and gplearn.

The paper's SR baseline runs populations of 1,000 (MC) and 10,000 (CPB, IB) for 1,000
generations on 70,000 samples, so its cost is per generation. Each tool is timed on the same
data and population: its fit at ``--short`` and at ``--long`` generations, and the difference
divided by the extra generations is its time per generation (set-up, data conversion and
final model selection cancel out). gprl's own per-generation record is reported beside it.

The data are D̂ of the paper's protocol where run directories with a trained NN policy are
given (``gprl baseline nn-policy RUN`` first): 70,000 of the NN's states and actions on the
world model, 2 inputs for MC and 4 for CPB. Without runs, a synthetic control law of the
same shapes. pyoperon and gplearn are optional (``pip install pyoperon gplearn``); a tool that
is not installed is reported as missing. Usage::

    python benchmarks/sr_speed.py --runs runs/mc-paper-seed0 runs/cpb-paper-seed0 --out results/issue-9/sr_speed.jsonl
    python benchmarks/sr_speed.py --quick        # seconds, synthetic data
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

THREADS = 2


def imitation_sets(runs: list[Path], n_samples: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, X, y)`` from each run's NN policy on its own world model (the paper's D̂)."""
    from gprl.baselines.imitation import imitation_data
    from gprl.baselines.networks import NeuralPolicy
    from gprl.data import Transitions
    from gprl.models import load_model
    from gprl.search.estimator import GPRL
    from gprl.search.inputs import policy_inputs
    from gprl.search.loop import SearchRun
    from gprl.settings import ExperimentSettings

    sets = []
    for directory in runs:
        settings = ExperimentSettings.read(directory)
        policy = NeuralPolicy.from_dict(json.loads((directory / "nn_policy.json").read_text())["policy"])
        data, model = Transitions.load(directory / "data.parquet"), load_model(directory / "model")
        run = SearchRun(GPRL(**settings.search_options(), progress=False), model, data, None)
        observations, actions = imitation_data(model, policy, n_samples=n_samples, horizon=run.horizon,
                                               protocol=settings.start_states, physics=run.physics, transitions=data)
        sets.append((f"{settings.benchmark} D-hat", policy_inputs(observations, run.normalization), actions[:, 0]))
    return sets


def synthetic_sets(n_samples: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(0)
    sets = []
    for width in (2, 4):
        X = rng.normal(size=(n_samples, width))
        y = np.clip(np.tanh(3 * X[:, 0]) + 0.5 * X[:, 1] * X[:, -1], -1, 1)
        sets.append((f"synthetic {n_samples} x {width}", X, y))
    return sets


def fitters(population: int) -> dict[str, Callable[[np.ndarray, np.ndarray, int], dict[str, Any]]]:
    """Per tool, ``fit(X, y, generations)`` -> its own numbers (the caller times the call)."""

    def gprl_fit(X: np.ndarray, y: np.ndarray, generations: int) -> dict[str, Any]:
        import gprl

        model = gprl.SymbolicRegressor(population_size=population, n_generations=generations, seed=0).fit(X, y)
        seconds = model.history_["seconds"].iloc[1:]
        return {"own_seconds_per_generation": float(seconds.median()) if len(seconds) else None,
                "best_error": float(model.pareto_front_["error"].min())}

    def pyoperon_fit(X: np.ndarray, y: np.ndarray, generations: int) -> dict[str, Any]:
        from pyoperon.sklearn import SymbolicRegressor

        model = SymbolicRegressor(population_size=population, generations=generations, n_threads=THREADS,
                                  allowed_symbols="add,sub,mul,div,tanh,abs,constant,variable",
                                  max_evaluations=10**12, random_state=0)
        model.fit(X, y)
        return {}

    def gplearn_fit(X: np.ndarray, y: np.ndarray, generations: int) -> dict[str, Any]:
        from gplearn.genetic import SymbolicRegressor

        SymbolicRegressor(population_size=population, generations=generations, n_jobs=THREADS,
                          function_set=("add", "sub", "mul", "div", "abs"), random_state=0).fit(X, y)
        return {}

    tools = {"gprl": gprl_fit}
    for name, module, fit in (("pyoperon", "pyoperon", pyoperon_fit), ("gplearn", "gplearn", gplearn_fit)):
        if importlib.util.find_spec(module) is not None:
            tools[name] = fit
    return tools


def per_generation(fit: Callable[..., dict[str, Any]], X: np.ndarray, y: np.ndarray, short: int, long: int,
                   repeats: int) -> dict[str, Any]:
    """Median over ``repeats`` of (T(long) − T(short)) / (long − short), after one untimed warm-up fit."""
    fit(X, y, 1)  # warm-up: imports, compilation, thread pools
    slopes, extra = [], {}
    for _ in range(repeats):
        started = time.perf_counter()
        fit(X, y, short)
        short_seconds = time.perf_counter() - started
        started = time.perf_counter()
        extra = fit(X, y, long)
        long_seconds = time.perf_counter() - started
        slopes.append((long_seconds - short_seconds) / (long - short))
    return {"seconds_per_generation": statistics.median(slopes), "all": slopes, **extra}


def cpu_model() -> str | None:
    """The processor's name (timings differ between the machines a benchmark runs on)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def gprl_commit() -> str | None:
    """The commit of the gprl checkout being timed, if it is one."""
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent, check=True,
                              capture_output=True, text=True).stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, nargs="*", default=[], help="run directories with nn_policy.json")
    parser.add_argument("--samples", type=int, default=70_000)
    parser.add_argument("--population", type=int, default=1000)
    parser.add_argument("--short", type=int, default=2)
    parser.add_argument("--long", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="5,000 samples, population 100, 1 and 3 generations")
    parser.add_argument("--out", type=Path, default=None, help="also append the JSON lines here")
    arguments = parser.parse_args()
    if arguments.quick:
        arguments.samples, arguments.population, arguments.short, arguments.long, arguments.repeats = 5000, 100, 1, 3, 1
    sets = imitation_sets(arguments.runs, arguments.samples) if arguments.runs else synthetic_sets(arguments.samples)
    tools = fitters(arguments.population)
    for name, X, y in sets:
        record: dict[str, Any] = {"record": "sr_generation", "data": name, "shape": list(X.shape),
                                  "population_size": arguments.population, "threads": THREADS,
                                  "cpu_count": os.cpu_count(), "machine": platform.processor() or platform.machine(),
                                  "cpu_model": cpu_model(), "gprl_commit": gprl_commit(), "date": time.strftime("%Y-%m-%d"),
                                  "missing": sorted({"pyoperon", "gplearn"} - set(tools))}
        for tool, fit in tools.items():  # one tool at a time: honest timings
            record[tool] = per_generation(fit, X, y, arguments.short, arguments.long, arguments.repeats)
        if "pyoperon" in record:
            record["gprl_over_pyoperon"] = (record["gprl"]["seconds_per_generation"]
                                            / record["pyoperon"]["seconds_per_generation"])
        line = json.dumps(record)
        print(line, flush=True)
        if arguments.out is not None:
            arguments.out.parent.mkdir(parents=True, exist_ok=True)
            with arguments.out.open("a", encoding="utf-8") as handle:
                handle.write(line + "\n")


if __name__ == "__main__":
    main()
