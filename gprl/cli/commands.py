"""Handlers behind the ``gprl`` sub-commands (argument parsing lives in :mod:`gprl.cli.main`)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

import gprl
from gprl.envs import resolve_benchmark


def collect(arguments: argparse.Namespace) -> int:
    """``gprl collect BENCHMARK``: generate the paper's batch data and save it."""
    benchmark = resolve_benchmark(arguments.benchmark)
    started = time.perf_counter()
    data = gprl.collect_transitions(
        benchmark,
        arguments.n_transitions,
        seed=arguments.seed,
        episode_length=arguments.episode_length,
        progress=True,
    )
    out = arguments.out or Path(f"{_slug(benchmark)}.parquet")
    path = data.save(out)
    terminal_share = float(np.mean(data.terminals))
    print(
        f"collected {len(data):,} transitions in {data.n_episodes} episodes of {benchmark} "
        f"in {time.perf_counter() - started:.1f} s -> {path}\n"
        f"  states: {', '.join(data.state_names)}; actions: {', '.join(data.action_names)}; "
        f"share of absorbing successor states: {terminal_share:.1%}"
    )
    return 0


def fit(arguments: argparse.Namespace) -> int:
    """``gprl fit DATA``: train a world model, save it and print its generalisation errors."""
    from gprl.models import make
    from gprl.cli.reports import model_report

    data = gprl.Transitions.load(arguments.data)
    name = arguments.world_model or ("recurrent" if data.history else "mlp")
    options: dict = {"seed": arguments.seed, "verbose": True}
    if arguments.max_epochs is not None:
        options["max_epochs"] = arguments.max_epochs
    model = make(name, **options)
    started = time.perf_counter()
    model.fit(data)
    seconds = time.perf_counter() - started
    out = arguments.out or arguments.data.with_name(arguments.data.stem + "-model")
    model.save(out)
    print(f"fitted {name} world model on {len(data):,} transitions in {seconds:.1f} s -> {out}")
    print(model_report(model, data, rollout_steps=arguments.rollout_steps, seed=arguments.seed))
    return 0


def run(arguments: argparse.Namespace) -> int:
    """``gprl run BENCHMARK``: the whole pipeline into a run directory."""
    from gprl.cli.run import RunConfig, run_pipeline

    config = RunConfig.for_benchmark(resolve_benchmark(arguments.benchmark), scale=arguments.scale, seed=arguments.seed)
    overrides = {
        "population_size": arguments.population_size,
        "n_generations": arguments.n_generations,
        "n_start_states": arguments.n_start_states,
        "start_states": arguments.start_states,
        "max_seconds": arguments.max_seconds,
    }
    config = config.replace(**{key: value for key, value in overrides.items() if value is not None})
    out = arguments.out or Path("runs") / f"{_slug(config.benchmark)}-{arguments.scale}-seed{arguments.seed}"
    result = run_pipeline(
        config,
        out,
        data_path=arguments.data,
        model_path=arguments.model,
        resume=arguments.resume,
        progress=not arguments.no_progress,
    )
    print(result.summary())
    return 0


def evaluate(arguments: argparse.Namespace) -> int:
    """``gprl evaluate FRONT``: score every entry of a front file on the real dynamics."""
    front = gprl.load_front(arguments.front)
    transitions = gprl.Transitions.load(arguments.data) if arguments.data else None
    scores = gprl.evaluate(
        front,
        front.benchmark,
        n_start_states=arguments.n_start_states,
        start_states=arguments.start_states,
        transitions=transitions,
        seed=arguments.seed,
    )
    with pd.option_context("display.max_colwidth", 80, "display.width", 160):
        print(scores.to_string(index=False))
    if arguments.out:
        scores.to_csv(arguments.out, index=False)
    return 0


def bench(arguments: argparse.Namespace) -> int:
    """``gprl bench``: JSON lines with generation time, model throughput and cache hit rate."""
    from gprl.cli.bench import run_benchmarks

    for record in run_benchmarks(quick=arguments.quick, n_generations=arguments.generations, seed=arguments.seed):
        print(json.dumps(record), flush=True)
    return 0


def _slug(benchmark: str) -> str:
    return benchmark.replace("gprl/", "").replace("/", "-").replace(":", "-").lower()
