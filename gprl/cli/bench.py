"""``gprl bench``: how fast is the search loop, measured, in JSON lines.

Records, all from one run on this machine so that their ratios mean something:

* ``model_step``: rows/s of one CPB world-model step at 10⁶ rows, with the machine's
  float32 matmul GFLOP/s and the fraction of it the model reaches;
* ``kernel_backends``: that step with the compiled (numba) and the torch kernel of the same
  model, measured alternately, against the 50 ms target;
* ``generation``: seconds per whole GPRL generation at the paper's CPB scale (population
  1000, 1000 start states from the data, T = 100, a trained CPB model), against the naive
  DEAP approach (``gp.compile`` per tree, one start state and one model call at a time),
  timed on a sample and scaled to the same number of evaluations;
* ``balancing_population``: the same for a population of distinct balancing policies, the
  expensive late-generation case where every live rollout runs the whole horizon;
* ``paper_generation`` (CPB and MC) and ``under_load``: late-generation paper
  generations with the paper's local search, idle and beside a busy process
  (:mod:`gprl.cli.bench_paper`);
* ``fitness_cache``: the share of requested evaluations the cache answered;
* ``ib_paper_generation``: an IB generation at Table 2's scale on the rolling model, beside
  the model step's FLOP floor (:mod:`gprl.cli.bench_ib`).

``gprl bench --only paper,ib`` measures some groups only (:data:`GROUPS`).
"""

from __future__ import annotations

import logging
import os
import statistics
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from deap import gp

from gprl.cli.timers import bench_model_step, matmul_gflops, model_step_rows_per_second, naive_deap_seconds_per_rollout
from gprl.data import collect_transitions

logger = logging.getLogger(__name__)

CART_POLE = "gprl/CartPole-v0"
# Discrete LQR gain of the linearised CPB physics (Q = diag(10, 1, 1, 1), R = 1), in action units.
LQR_GAIN = (8.3385, 2.1954, 0.7370, 1.2783)


#: the record groups, measured in this order; ``gprl bench --only`` names some of them
GROUPS = {
    "model": ("model_step", "kernel_backends"),
    "generation": ("generation", "balancing_population", "fitness_cache"),
    "paper": ("paper_generation", "under_load"),
    "ib": ("ib_paper_generation",),
}


def run_benchmarks(*, quick: bool = False, n_generations: int = 3, seed: int = 0,
                   only: tuple[str, ...] | None = None) -> Iterator[dict[str, Any]]:
    """Yield the benchmark records one by one (each is printed as soon as it is measured).

    Args:
        only: record groups (keys of :data:`GROUPS`) to measure; None for all.
    """
    unknown = sorted(set(only or ()) - set(GROUPS))
    if unknown:
        raise ValueError(f"unknown benchmark group(s) {', '.join(unknown)}; choose from {', '.join(GROUPS)}.")
    wanted = set(only or GROUPS)
    if wanted & {"model", "generation"}:
        yield from _cart_pole_records(quick=quick, n_generations=n_generations, seed=seed, wanted=wanted)
    if "paper" in wanted:
        yield from late_generation_records(quick=quick, seed=seed)
    if "ib" in wanted:
        from gprl.cli.bench_ib import ib_late_run, ib_paper_generation_record

        run = ib_late_run(quick=quick, seed=seed)
        yield {**ib_paper_generation_record(run, n_generations=1), **_machine()}


def _cart_pole_records(*, quick: bool, n_generations: int, seed: int, wanted: set[str]) -> Iterator[dict[str, Any]]:
    """``model_step`` and ``kernel_backends``; ``generation``, ``balancing_population`` and ``fitness_cache``."""
    from gprl.models.mlp import MLPWorldModel

    sizes = _sizes(quick)
    data = collect_transitions(CART_POLE, 10_000, seed=seed)
    started = time.perf_counter()
    model = MLPWorldModel(seed=seed, **({"max_epochs": 20} if quick else {})).fit(data)
    fit_seconds = time.perf_counter() - started
    if "model" in wanted:
        yield from _model_records(model, sizes, fit_seconds)
    if "generation" not in wanted:
        return
    generation, search = _time_generations(model, data, sizes, n_generations, seed)
    naive = _time_naive_deap(model, search, sizes)
    per_generation = generation["seconds_per_generation"]
    naive_per_generation = naive["seconds_per_evaluation"] * generation["evaluations_per_generation"]
    yield {
        "record": "generation",
        **generation,
        "naive_deap_seconds_per_generation": naive_per_generation,
        "naive_deap_sample": naive["sample"],
        "speedup_vs_naive_deap": naive_per_generation / per_generation,
        "target_seconds_per_generation": 4.0,
        **_machine(),
    }
    yield {"record": "balancing_population", **_time_balancing(model, search, sizes, seed), **_machine()}
    stats = search.fitness_stats_
    requested = stats.n_cache_hits + stats.n_evaluations + stats.n_duplicates
    yield {
        "record": "fitness_cache",
        "n_requested": requested,
        "n_cache_hits": stats.n_cache_hits,
        "n_duplicates_in_batch": stats.n_duplicates,
        "n_evaluations": stats.n_evaluations,
        "hit_rate": (stats.n_cache_hits + stats.n_duplicates) / requested if requested else 0.0,
    }


def _model_records(model: Any, sizes: dict[str, Any], fit_seconds: float) -> Iterator[dict[str, Any]]:
    """The CPB world model's step: rows/s against the matmul peak, and both kernel backends."""
    peak = matmul_gflops()
    yield {
        "record": "model_step",
        **bench_model_step(model, n_rows=sizes["model_rows"]),
        "benchmark": CART_POLE,
        "fit_seconds": fit_seconds,
        "machine_matmul_gflops": peak,
        **_machine(),
    }
    yield {"record": "kernel_backends", **compare_kernel_backends(model, sizes["model_rows"]), **_machine()}


def late_generation_records(*, quick: bool, seed: int) -> Iterator[dict[str, Any]]:
    """``paper_generation`` for CPB and MC, then ``under_load`` on the CPB run (see bench_paper)."""
    from gprl.cli.bench_paper import late_run, paper_generation_record, under_load_record

    evolve = {"evolve_generations": 2 if quick else 50, "evolve_start_states": 10 if quick else 50}
    sample = {"naive_individuals": 2 if quick else 10, "naive_start_states": 2 if quick else 30}
    cart_pole = None
    for benchmark in (CART_POLE, "gprl/MountainCar-v0"):
        run = late_run(benchmark, quick=quick, seed=seed, **evolve)
        yield {**paper_generation_record(run, evolved_generations=evolve["evolve_generations"],
                                         n_generations=1 if quick else 3, **sample), **_machine()}
        cart_pole = cart_pole or run
    yield {**under_load_record(cart_pole, rounds=1 if quick else 2), **_machine()}


def _sizes(quick: bool) -> dict[str, Any]:
    """The search sizes of the CPB experiment at the paper's scale (smoke with ``quick``), plus
    the benchmark's own sample sizes."""
    from gprl.envs.registry import get_benchmark
    from gprl.settings import experiment_settings

    settings = experiment_settings(CART_POLE, "smoke" if quick else "paper")
    return {
        "population_size": settings.population_size,
        "n_start_states": settings.n_start_states,
        "start_states": settings.start_states,
        "horizon": get_benchmark(CART_POLE).checked_horizon(settings.horizon),
        "model_rows": 100_000 if quick else 1_000_000,
        "naive_individuals": 2 if quick else 10,
        "naive_start_states": 2 if quick else 30,
    }


def compare_kernel_backends(model: Any, n_rows: int, *, rounds: int = 3, repeats: int = 5) -> dict[str, Any]:
    """Best seconds per step of ``model`` with each available kernel backend, on the same rows.

    The backends are timed in alternating rounds, so that a slow spell of the machine hits
    both; ``speedup`` is torch's time over the compiled kernel's.
    """
    from gprl.models import compiled_kernel

    backends = ["compiled", "torch"] if compiled_kernel.available() else ["torch"]
    twins = {backend: model.with_kernel_backend(backend) for backend in backends}
    best = dict.fromkeys(backends, float("inf"))
    for _ in range(rounds):
        for backend, twin in twins.items():
            timing = model_step_rows_per_second(twin, n_rows, repeats, seed=0, peak_gflops=1.0)
            best[backend] = min(best[backend], timing["seconds_per_step"])
    record: dict[str, Any] = {"n_rows": n_rows, "default_backend": model.kernel_backend_,
                              "target_seconds_per_step": 0.05 * n_rows / 1_000_000}
    record.update({f"{backend}_seconds_per_step": seconds for backend, seconds in best.items()})
    record["speedup"] = best["torch"] / best["compiled"] if "compiled" in best else None
    return record


def _time_generations(model: Any, data: Any, sizes: dict[str, int], n_generations: int, seed: int) -> tuple[dict, Any]:
    from gprl.search.estimator import GPRL

    search = GPRL(
        population_size=sizes["population_size"],
        n_start_states=sizes["n_start_states"],
        horizon=sizes["horizon"],
        start_states=sizes["start_states"],
        n_generations=n_generations,
        seed=seed,
    ).fit(model, data)
    history = search.history_.iloc[1:]  # generation 0 is initialisation only
    seconds = history["seconds"].tolist()
    return {
        "population_size": sizes["population_size"],
        "n_start_states": sizes["n_start_states"],
        "horizon": sizes["horizon"],
        "start_states": sizes["start_states"],
        "n_generations_timed": len(seconds),
        "seconds_per_generation": statistics.median(seconds),
        "seconds_per_generation_all": seconds,
        "evaluations_per_generation": float(history["n_evaluations"].mean()),
        "threads": torch.get_num_threads(),
    }, search


def balancing_population(primitive_set: Any, size: int, rng: np.random.Generator) -> list[Any]:
    """Distinct linear laws around the LQR gain: every live rollout runs the whole horizon.

    This is the expensive, late-generation case (a search's population converges to
    balancing policies), unlike the random early generations that fail at once.
    """
    from gprl.gp.individual import PolicyIndividual
    from gprl.gp.primitive import Constant

    mapping = primitive_set.pset.mapping
    population = []
    for _ in range(size):
        gains = np.asarray(LQR_GAIN) * rng.uniform(0.7, 1.3, 4)
        terms = [[mapping["mul"], Constant(gain), mapping[name]] for gain, name in zip(gains, primitive_set.variable_names)]
        nodes = [mapping["add"], mapping["add"], *terms[0], *terms[1], mapping["add"], *terms[2], *terms[3]]
        population.append(PolicyIndividual([gp.PrimitiveTree(nodes)]))
    return population


def _time_balancing(model: Any, search: Any, sizes: dict[str, int], seed: int) -> dict[str, Any]:
    """Fitness seconds for a whole population of balancing policies, and the naive approach on it."""
    from gprl.search.fitness import ModelReturn

    scoring = search.pareto_front_.fitness_info
    population = balancing_population(search.primitive_set_, sizes["population_size"], np.random.default_rng(seed))
    fitness = ModelReturn(
        model, search.start_states_, primitive_set=search.primitive_set_,
        horizon=scoring["horizon"], gamma=scoring["gamma"], cache=False,
    )
    fitness(population[:10])  # warm-up
    started = time.perf_counter()
    values = fitness(population)
    seconds = time.perf_counter() - started
    naive = _time_naive_deap(model, search, sizes, population)
    naive_seconds = naive["seconds_per_evaluation"] * len(population)
    return {
        "population_size": len(population),
        "seconds_per_population": seconds,
        "best_penalty": float(-values.max()),
        "naive_deap_seconds_per_population": naive_seconds,
        "naive_deap_sample": naive["sample"],
        "speedup_vs_naive_deap": naive_seconds / seconds,
    }


def _time_naive_deap(model: Any, search: Any, sizes: dict[str, int], population: list[Any] | None = None) -> dict[str, Any]:
    """Seconds per evaluated individual of a plain DEAP evaluation, from a timed sample."""
    sample = (population or search.population_)[: sizes["naive_individuals"]]
    starts = np.asarray(model_start_states(search, sizes["naive_start_states"], np.random.default_rng(0)))
    scoring = search.pareto_front_.fitness_info
    timing = naive_deap_seconds_per_rollout(model, search.primitive_set_, sample, starts, scoring["horizon"], scoring["gamma"])
    return {
        "seconds_per_evaluation": timing["seconds_per_rollout"] * sizes["n_start_states"],
        "sample": {"individuals": timing["individuals"], "start_states": timing["start_states"], "seconds": timing["seconds"]},
    }


def model_start_states(search: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """A few of the run's own start states (the naive approach must do the same work)."""
    starts = search.start_states_
    return starts[rng.choice(len(starts), size=min(n, len(starts)), replace=False)]


def _machine() -> dict[str, Any]:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"cpu_count": os.cpu_count(), "load_average_1min": load, "torch": torch.__version__}
