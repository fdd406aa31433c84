"""``gprl bench``'s Industrial Benchmark record: a paper generation on the rolling model.

Table 2 runs the IB with population 1,000 on 100 training start states for T = 100 steps,
and the paper's local search adds 100 mutation copies of each of the 100 best individuals
per complexity: about 10^4 policies x 100 start states x 100 steps = 10^8 model rows per
generation, each a step of two GRU nets. The record times such a generation on the
rolling model (:class:`~gprl.models.rolling.RollingWorldModel`) after the population
has evolved a few generations (on fewer start states), and puts the *FLOP floor* beside
it: the rows stepped times the model's multiply-adds per row, at the machine's float32
matmul rate measured in the same run. No implementation of this model step can be faster
than that floor here; the rest is the interpreter, the bookkeeping and the memory traffic.
Rows that share their state and action with a twin take its result without a model row
(:mod:`gprl.search.twin_rows`): ``model_rows_per_generation`` counts the rows the model
computed and ``flop_floor_seconds_model_rows`` is the floor for those.

The model is trained for only a few epochs on a small data set: the cost of a step does
not depend on the weights, only on the nets' sizes (and the population's on what it
evolved into, which a few generations already shape).
"""

from __future__ import annotations

import statistics
from typing import Any

from gprl.cli.timers import matmul_gflops

IB = "gprl/IndustrialBenchmark-v0"
TARGET_SECONDS = 10.0  # issue 8, item 4


def rolling_model_flops_per_row(model: Any) -> int:
    """Multiply-adds x 2 of one rolling-model step per row: every weight of both nets (GRU cell
    and head) is used once per step, so twice the weight count (biases excluded)."""
    return 2 * sum(int(parameter.numel()) for net in model.nets_ for name, parameter in net.named_parameters()
                   if "weight" in name)


def ib_late_run(*, quick: bool, seed: int) -> Any:
    """A :class:`~gprl.search.loop.SearchRun` at Table 2's IB settings on a rolling model,
    with a population evolved for a few generations first."""
    import gprl
    from gprl.models.rolling import RollingWorldModel
    from gprl.search.loop import SearchRun
    from gprl.settings import experiment_settings

    settings = experiment_settings(IB, "smoke" if quick else "paper", seed=seed)
    data = gprl.collect_transitions(IB, 3_000 if quick else 20_000, seed=seed, progress=False)
    model = RollingWorldModel(seed=seed, max_epochs=1 if quick else 2, training="one_step", progress=False).fit(data)
    options = {**settings.search_options(), "checkpoint_every": 10**9, "progress": False}
    if quick:
        options.update(population_size=40, n_start_states=5)
    evolved = gprl.GPRL(**{**options, "n_generations": 1 if quick else 3,
                           "n_start_states": min(10, options["n_start_states"])}).fit(model, data)
    search = gprl.GPRL(**options)
    search._validate()
    run = SearchRun(search, model, data, None)
    run.initialise(evolved.population_)  # scored afresh on the paper's start states
    return run


def ib_paper_generation_record(run: Any, *, n_generations: int) -> dict[str, Any]:
    """Time ``n_generations`` generations of ``run`` and state the model step's FLOP floor."""
    from gprl.cli.bench_paper import timed_generations

    stats = run.fitness.stats
    started = stats.as_dict()
    seconds, evaluations, rows, _ = timed_generations(run, n_generations)
    peak = matmul_gflops()
    flops = rolling_model_flops_per_row(run.model)
    rows_per_generation = statistics.median(rows)
    after = stats.as_dict()
    spent = {key: value - started[key] for key, value in after.items() if key.startswith("seconds")}
    # rows that took their twin's result (gprl.search.twin_rows) were counted but not passed to the model
    model_rows = rows_per_generation - (after["n_twin_rows"] - started["n_twin_rows"]) / n_generations
    return {
        "record": "ib_paper_generation",
        "benchmark": IB,
        "model": repr(run.model),
        "population_size": run.search.population_size,
        "n_start_states": len(run.start_states),
        "horizon": run.horizon,
        "n_mutation_copies": run.search.mutation_copies(),
        "seconds_per_generation": statistics.median(seconds),
        "seconds_per_generation_all": seconds,
        "evaluations_per_generation": statistics.median(evaluations),
        "rows_per_generation": rows_per_generation,
        "model_flops_per_row": flops,
        "machine_matmul_gflops": peak,
        # the model step alone, at the machine's matmul rate: a bound no implementation beats here
        "flop_floor_seconds_per_generation": rows_per_generation * flops / (peak * 1e9),
        "model_rows_per_generation": model_rows,  # one per group of twin rows
        "flop_floor_seconds_model_rows": model_rows * flops / (peak * 1e9),
        "model_seconds_per_generation": spent["seconds_model"] / n_generations,
        "target_seconds_per_generation": TARGET_SECONDS,
        "fitness_seconds": {key: round(value, 4) for key, value in spent.items()},  # their sum
    }
