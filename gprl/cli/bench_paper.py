"""``gprl bench``'s late-generation records: a paper generation, idle and beside a busy process.

The expensive generations of a paper-scale run are the late ones: the population has
converged to good, long-balancing policies, and the paper's local search rolls out N·r_a
copies of each of the N·r_m best per complexity (CPB: 100 × 100 copies on top of 450
crossover children and 300 new random individuals). The early, random generations fail
at once and say little. So each record first *evolves* a population for
``evolve_generations`` generations at the paper's population size (on fewer start states,
which only makes evolving cheaper), then times whole generations of the paper's setting
(Table 2) continuing from it:

* ``paper_generation``: seconds, evaluations and model rows per generation, against the
  naive DEAP approach (``gp.compile`` per tree, one start state and one model call at a
  time) timed on a sample of the same population in the same run;
* ``under_load``: the same generation idle and with one busy-looping process beside it,
  alternately, and the ratio (:mod:`gprl.threads` chose the thread counts and wait policy).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

from gprl.cli.timers import naive_deap_seconds_per_rollout

TARGET_SECONDS = {"gprl/CartPole-v0": 2.0, "gprl/MountainCar-v0": 0.5}
BUSY_LOOP = "import time\nend = time.time() + 600\nwhile time.time() < end:\n    pass\n"


def late_run(benchmark: str, *, quick: bool, seed: int, evolve_generations: int, evolve_start_states: int) -> Any:
    """A :class:`~gprl.search.loop.SearchRun` at the paper's settings whose population evolved first."""
    import gprl
    from gprl.models.mlp import MLPWorldModel
    from gprl.search.loop import SearchRun
    from gprl.settings import experiment_settings

    settings = experiment_settings(benchmark, "smoke" if quick else "paper", seed=seed)
    data = gprl.collect_transitions(benchmark, settings.n_transitions, seed=seed, progress=False)
    model = MLPWorldModel(**settings.model_options(), progress=False).fit(data)
    options = {**settings.search_options(), "checkpoint_every": 10**9, "progress": False}
    evolved = gprl.GPRL(**{**options, "n_generations": evolve_generations,
                           "n_start_states": min(evolve_start_states, settings.n_start_states)}).fit(model, data)
    search = gprl.GPRL(**options)
    search._validate()
    run = SearchRun(search, model, data, None)
    run.initialise(evolved.population_)  # scored afresh on the paper's start states
    return run


def timed_generations(run: Any, n_generations: int) -> tuple[list[float], list[int], list[int], list[int]]:
    """Seconds, evaluations (pruned ones included), model rows and pruned proposals of each of
    ``n_generations`` generations of ``run``."""
    stats = run.fitness.stats
    seconds, evaluations, rows, pruned = [], [], [], []
    for _ in range(n_generations):
        before = (stats.n_evaluations, stats.n_pruned, stats.n_rows_stepped)
        seconds.append(run.next_generation().seconds)
        evaluations.append(stats.n_evaluations - before[0] + stats.n_pruned - before[1])
        pruned.append(stats.n_pruned - before[1])
        rows.append(stats.n_rows_stepped - before[2])
    return seconds, evaluations, rows, pruned


def paper_generation_record(run: Any, *, evolved_generations: int, n_generations: int, naive_individuals: int,
                            naive_start_states: int) -> dict[str, Any]:
    """Time ``n_generations`` late generations and the naive DEAP approach on their population."""
    stats = run.fitness.stats
    started = stats.as_dict()
    seconds, evaluations, rows, pruned = timed_generations(run, n_generations)
    sample = run.population[:naive_individuals]
    picks = np.random.default_rng(0).choice(len(run.start_states), size=min(naive_start_states, len(run.start_states)),
                                            replace=False)
    naive = naive_deap_seconds_per_rollout(run.model, run.primitive_set, sample, run.start_states[picks],
                                           run.horizon, run.gamma)
    per_generation = statistics.median(seconds)
    evaluations_per_generation = statistics.median(evaluations)
    naive_per_generation = naive["seconds_per_rollout"] * len(run.start_states) * evaluations_per_generation
    benchmark = run.benchmark.id if run.benchmark is not None else None
    return {
        "record": "paper_generation",
        "benchmark": benchmark,
        "population_size": run.search.population_size,
        "n_start_states": len(run.start_states),
        "n_live_start_states": len(run.fitness.live_start_states),
        "horizon": run.horizon,
        "n_mutation_copies": run.search.mutation_copies(),
        "evolved_generations": evolved_generations,
        "seconds_per_generation": per_generation,
        "seconds_per_generation_all": seconds,
        "evaluations_per_generation": evaluations_per_generation,
        "pruned_per_generation": statistics.median(pruned),
        "rows_per_generation": statistics.median(rows),
        "naive_deap_seconds_per_generation": naive_per_generation,
        "naive_deap_sample": {key: naive[key] for key in ("individuals", "start_states", "seconds")},
        "speedup_vs_naive_deap": naive_per_generation / per_generation,
        "target_seconds_per_generation": TARGET_SECONDS.get(benchmark),
        **model_floor(run.model, statistics.median(rows), (stats.seconds_model - started["seconds_model"]) / n_generations),
        # where the timed generations' fitness time went (their sum, not per generation)
        "fitness_seconds": {key: round(value - started[key], 4) for key, value in stats.as_dict().items()
                            if key.startswith("seconds")},
    }


def model_floor(model: Any, rows_per_generation: float, model_seconds: float) -> dict[str, Any]:
    """The model step's share of a generation beside its FLOP floor: the rows stepped times the
    nets' multiply-adds per row at the machine's float32 matmul rate, measured now."""
    from gprl.cli.timers import matmul_gflops

    flops = getattr(model, "flops_per_row", None)
    if flops is None:
        return {"model_seconds_per_generation": model_seconds}
    peak = matmul_gflops()
    return {"model_flops_per_row": int(flops), "machine_matmul_gflops": peak,
            "flop_floor_seconds_per_generation": rows_per_generation * flops / (peak * 1e9),
            "model_seconds_per_generation": model_seconds}


def under_load_record(run: Any, *, rounds: int = 2) -> dict[str, Any]:
    """Generation seconds idle and beside one busy-looping process, measured alternately."""
    from gprl import threads

    idle, loaded = [], []
    for _ in range(rounds):
        idle.append(run.next_generation().seconds)
        busy = subprocess.Popen([sys.executable, "-c", BUSY_LOOP])
        try:
            time.sleep(0.5)  # let it reach its loop
            loaded.append(run.next_generation().seconds)
        finally:
            busy.kill()
            busy.wait()
    idle_seconds, loaded_seconds = statistics.median(idle), statistics.median(loaded)
    return {
        "record": "under_load",
        "benchmark": run.benchmark.id if run.benchmark is not None else None,
        "idle_seconds": idle_seconds,
        "loaded_seconds": loaded_seconds,
        "ratio": loaded_seconds / idle_seconds,
        "idle_seconds_all": idle,
        "loaded_seconds_all": loaded,
        "target_ratio": 2.5,
        "passive_pool": threads.passive_pool(),
        "kernel_threads": threads.kernel_threads(),
    }
