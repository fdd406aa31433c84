"""The Industrial Benchmark experiment: ten GPRL runs on one data set and one world model.

As the paper (§4, Table 2: population 1,000, 1,000 generations, 100 training start states,
T = 100), every run searches three-equation policies (Δv, Δg, Δh) over the 180 lagged
observations on the *same* recurrent world model; only the search seed differs. Each run is
a ``gprl run`` directory ``OUT/seed<s>`` with its checkpoint, so a killed experiment resumes
where it stopped (run the same command again); ``OUT/shared`` holds the data and model.

Results, costs per step (the paper reports the IB's mean cost per step; lower is better):

* ``OUT/runs.csv``: per run, generations, front size, median seconds per generation, and the
  best entry's cost on the model and on the real IB from held-out branch points;
* ``OUT/summary.csv``: per complexity, medians over the runs of the model and real cost of
  each run's best entry at that complexity or simpler;
* ``OUT/policies_21_29.md``: the equations of complexity 21 to 29 of every run (the paper's
  Fig. 8), with their costs.

The paper's references: its NN policy 165.5 per step on the real IB, the zero action ≈ 213
and random actions ≈ 257 (``zero_action_real.csv`` of each run has this setup's zero action).
Usage::

    python examples/industrial_benchmark.py --out runs/ib                 # paper scale
    python examples/industrial_benchmark.py --out runs/ib --world-model rolling --seeds 0 1 2
    python examples/industrial_benchmark.py --quick --out /tmp/ib         # seconds, for CI
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import pandas as pd

from gprl import load_front
from gprl.atomic import write_atomically
from gprl.cli.shared_runs import front_table, median_fronts, run_sharing
from gprl.settings import experiment_settings

logger = logging.getLogger(__name__)

BENCHMARK = "industrial-benchmark"
PAPER_NN_COST = 165.5  # the paper's NN policy on the real IB, per step
FIGURE_COMPLEXITIES = (21, 29)  # the paper's Fig. 8


def run_experiment(out: Path, *, seeds: list[int], scale: str, n_generations: int | None,
                   world_model: str | None, normalize_inputs: str | None) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """Run (or resume) every seed; return the per-run table, the summary and the Fig. 8 listing."""
    base = experiment_settings(BENCHMARK, scale)
    changes = {"n_generations": n_generations, "world_model": world_model, "normalize_inputs": normalize_inputs}
    base = base.replace(**{key: value for key, value in changes.items() if value is not None})
    fronts, runs, listing = [], [], ["# IB policies of complexity 21-29 (cost per step: model / real)", ""]
    for seed in seeds:
        directory = out / f"seed{seed}"
        if not run_sharing(base.replace(seed=seed), directory, out / "shared"):
            logger.info("%s done already", directory)
        table = front_table(directory).assign(seed=seed, experiment="ib")
        fronts.append(table)
        history = pd.read_csv(directory / "history.csv").iloc[1:]
        front = load_front(directory / "front.json")
        best = table.loc[table["model_return"].idxmax()]
        zero = pd.read_csv(directory / "zero_action_real.csv")["real_return"].iloc[0]
        runs.append({"seed": seed, "generations": int(history["generation"].max()) if len(history) else 0,
                     "front_size": len(front), "median_seconds_per_generation": float(history["seconds"].median()),
                     "best_complexity": float(best["complexity"]), "best_model_cost": -float(best["model_return"]),
                     "best_real_cost": -float(best["real_return_data"]), "zero_action_real_cost": -float(zero)})
        listing.append(f"## seed {seed}")
        for entry in front:
            if FIGURE_COMPLEXITIES[0] <= entry.complexity <= FIGURE_COMPLEXITIES[1]:
                real = table.loc[table["complexity"] == entry.complexity, "real_return_data"].iloc[0]
                listing.append(f"- complexity {entry.complexity:g}: cost {-entry.model_return:.1f} / {-real:.1f}")
                listing.extend(f"  - {name} = {text}" for name, text in
                               zip(front.actions, entry.policy.expression_strings))
        listing.append("")
    summary = median_fronts(pd.concat(fronts, ignore_index=True), by=["experiment"]).drop(columns="experiment")
    summary = summary.assign(median_model_cost=-summary["median_model_return"],
                             median_real_cost=-summary["median_real_return_data"])
    return pd.DataFrame(runs), summary[["complexity", "n_seeds", "median_model_cost", "median_real_cost"]], "\n".join(listing)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/industrial-benchmark"))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--generations", type=int, default=None, help="fewer than Table 2's, when time forces it")
    parser.add_argument("--world-model", default=None, help="recurrent (the paper's, default) or rolling")
    parser.add_argument("--normalize-inputs", default=None, help="data (default) or paper (the paper's constants)")
    parser.add_argument("--quick", action="store_true", help="smoke scale: seconds, nothing meaningful")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    runs, summary, listing = run_experiment(
        arguments.out, seeds=arguments.seeds, scale="smoke" if arguments.quick else "paper",
        n_generations=arguments.generations, world_model=arguments.world_model,
        normalize_inputs=arguments.normalize_inputs)
    write_atomically(arguments.out / "runs.csv", lambda path: runs.to_csv(path, index=False))
    write_atomically(arguments.out / "summary.csv", lambda path: summary.to_csv(path, index=False))
    write_atomically(arguments.out / "policies_21_29.md", lambda path: Path(path).write_text(listing + "\n"))
    print(runs.to_string(index=False, float_format=lambda value: f"{value:.4g}"))
    print(summary.to_string(index=False, float_format=lambda value: f"{value:.4g}"))
    print(f"the paper's NN policy: {PAPER_NN_COST} per step on the real IB; zero action ~213, random actions ~257")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
