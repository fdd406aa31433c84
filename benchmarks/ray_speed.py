"""Seconds per paper-scale generation in-process and on Ray actors, from the same state.

A run directory supplies the data and world model (``data.parquet``, ``model/``) and, if it
has one, a late population (``checkpoint.json``); the search uses Table 2's settings for its
benchmark (``gprl.settings``, scale ``paper``) unless ``--start-states`` etc. say otherwise.
From that one state, whole generations are timed alternately with the local backend and
with ``--workers`` Ray actors on a local Ray instance (both must give the same population
and front: checked), and the round trip of a tiny batch measures Ray's fixed cost per
generation. One JSON line per benchmark::

    python benchmarks/ray_speed.py --run runs/cpb-paper-seed0
    python benchmarks/ray_speed.py --run runs/ib-accuracy --model rolling-model --benchmark industrial-benchmark
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import gprl
from gprl.data import Transitions
from gprl.models import load_model
from gprl.search.loop import SearchRun
from gprl.search.checkpoint import read_checkpoint
from gprl.settings import experiment_settings


def search_run(directory: Path, model_dir: str, benchmark: str, backend: object, overrides: dict) -> SearchRun:
    settings = experiment_settings(benchmark, "paper", seed=0).replace(**overrides)
    search = gprl.GPRL(**{**settings.search_options(), "checkpoint_every": 10**9, "progress": False}, backend=backend)
    search._validate()
    return SearchRun(search, load_model(directory / model_dir), Transitions.load(directory / "data.parquet"), None)


def snapshot(run: SearchRun, path: Path) -> dict:
    run.search.checkpoint_path = path
    run.save_checkpoint(0.0)
    return read_checkpoint(path)


def timed_generation(run: SearchRun, state: dict) -> tuple[float, list[str], dict]:
    run.restore(state)
    before = run.fitness.stats.as_dict()
    started = time.perf_counter()
    run.next_generation()
    seconds = time.perf_counter() - started
    after = run.fitness.stats.as_dict()
    texts = [";".join(str(tree) for tree in individual) for individual in run.population]
    return seconds, texts, {name: after[name] - before[name] for name in ("n_evaluations", "n_pruned", "n_rows_stepped",
                                                                          "n_offloaded")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="run directory with data.parquet and a model")
    parser.add_argument("--model", default="model", help="the model's directory inside --run (default: model)")
    parser.add_argument("--benchmark", default=None, help="default: the run's config.json")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2, help="generations timed per backend")
    parser.add_argument("--n-start-states", type=int, default=None)
    arguments = parser.parse_args(argv)
    config = json.loads((arguments.run / "config.json").read_text()) if (arguments.run / "config.json").is_file() else {}
    benchmark = arguments.benchmark or config["benchmark"]
    overrides = {} if arguments.n_start_states is None else {"n_start_states": arguments.n_start_states}

    backend = gprl.RayBackend(workers=arguments.workers, num_cpus=arguments.workers)
    local = search_run(arguments.run, arguments.model, benchmark, "local", overrides)
    checkpoint = arguments.run / "checkpoint.json"
    if checkpoint.is_file():
        local.restore(read_checkpoint(checkpoint))
    else:
        local.initialise()
    with tempfile.TemporaryDirectory() as scratch:
        state = snapshot(local, Path(scratch) / "state.json")
        started = time.perf_counter()
        remote = search_run(arguments.run, arguments.model, benchmark, backend, overrides)
        actors_seconds = time.perf_counter() - started
        times: dict[str, list[float]] = {"local": [], "ray": []}
        populations, counts = {}, {}
        for _ in range(arguments.repeats):
            for name, run in (("local", local), ("ray", remote)):
                seconds, populations[name], counts[name] = timed_generation(run, state)
                times[name].append(seconds)
        executor = remote.fitness.executor
        trivial = [[gprl_tree("0.0", remote)] * remote.n_actions for _ in range(2 * arguments.workers)]
        round_trips = []
        for _ in range(5):
            started = time.perf_counter()
            executor.evaluate(trivial, np.full(len(trivial), -np.inf), 10**9)
            round_trips.append(time.perf_counter() - started)
        remote.close()
    backend.close()
    record = {
        "record": "ray_generation", "benchmark": benchmark, "workers": arguments.workers,
        "population_size": local.search.population_size, "n_start_states": len(local.start_states),
        "late_population": checkpoint.is_file(), "generation": int(state["generation"]) + 1,
        "local_seconds_per_generation": statistics.median(times["local"]),
        "ray_seconds_per_generation": statistics.median(times["ray"]),
        "speedup": statistics.median(times["local"]) / statistics.median(times["ray"]),
        "ray_round_trip_seconds": statistics.median(round_trips),
        "ray_actor_start_seconds": actors_seconds,
        "same_population": populations["local"] == populations["ray"],
        "counts_local": counts["local"], "counts_ray": counts["ray"],
        "local_seconds_all": times["local"], "ray_seconds_all": times["ray"],
        "cpu_count": len(__import__("os").sched_getaffinity(0)),
    }
    print(json.dumps(record), flush=True)
    return 0 if record["same_population"] else 1


def gprl_tree(text: str, run: SearchRun):
    from gprl.gp.individual import tree_from_prefix_string

    return tree_from_prefix_string(text, run.primitive_set)


if __name__ == "__main__":
    sys.exit(main())
