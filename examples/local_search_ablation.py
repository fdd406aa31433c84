"""Ablation: the paper's local search against gprl's earlier tournament reading, per benchmark.

Two variants, each run with several search seeds on *one* data set and world model per
benchmark (the model is not what is compared):

* ``paper``: auto-cancellation on the N·r_a best, terminal mutation on the N·r_m best per
  complexity with N·r_a copies each (Hein, Udluft & Runkler 2018, §3 and the GA listing);
* ``tournament``: both operators on tournament winners, 5 copies per mutation.

Each run is a ``gprl run`` directory under ``OUT/<benchmark>/<variant>-seed<s>`` with its
checkpoint, so a killed ablation resumes where it stopped (run the same command again).
``OUT/summary.csv`` lists, per benchmark, variant and complexity, the median over seeds of
the best model return and of the real return (held-out start states) of the front entry at
that complexity or the best simpler one; ``OUT/runs.csv`` per run the front size and the
median seconds per generation. Usage::

    python examples/local_search_ablation.py --out runs/ablation            # paper scale
    python examples/local_search_ablation.py --out runs/ablation --generations 200 --benchmarks mountain-car
    python examples/local_search_ablation.py --quick --out /tmp/ablation    # seconds, for CI
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import pandas as pd

from gprl import load_front
from gprl.atomic import write_atomically
from gprl.cli.shared_runs import front_table, median_fronts, run_sharing
from gprl.envs.registry import get_benchmark
from gprl.settings import experiment_settings

logger = logging.getLogger(__name__)

VARIANTS = {
    "paper": {"local_search": "best", "n_mutation_copies": None},
    "tournament": {"local_search": "tournament", "n_mutation_copies": 5},
}


def run_ablation(out: Path, *, benchmarks: list[str], seeds: list[int], scale: str,
                 n_generations: int | None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run (or resume) every benchmark x variant x seed; return the summary and per-run tables."""
    fronts, runs = [], []
    for name in benchmarks:
        benchmark = get_benchmark(name)
        base = experiment_settings(benchmark, scale)
        if n_generations is not None:
            base = base.replace(n_generations=n_generations)
        shared = out / benchmark.slug / "shared"
        for variant, options in VARIANTS.items():
            for seed in seeds:
                directory = out / benchmark.slug / f"{variant}-seed{seed}"
                if not run_sharing(base.replace(seed=seed, **options), directory, shared):
                    logger.info("%s done already", directory)
                fronts.append(front_table(directory).assign(benchmark=benchmark.id, variant=variant, seed=seed))
                history = pd.read_csv(directory / "history.csv").iloc[1:]
                front = load_front(directory / "front.json")
                runs.append({"benchmark": benchmark.id, "variant": variant, "seed": seed,
                             "generations": int(history["generation"].max()) if len(history) else 0,
                             "front_size": len(front),
                             "median_seconds_per_generation": float(history["seconds"].median()),
                             "best_model_return": front.best().model_return})
    return median_fronts(pd.concat(fronts, ignore_index=True), by=["benchmark", "variant"]), pd.DataFrame(runs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/local-search-ablation"))
    parser.add_argument("--benchmarks", nargs="+", default=["mountain-car", "cart-pole"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--generations", type=int, default=None, help="fewer than Table 2's, when time forces it")
    parser.add_argument("--quick", action="store_true", help="smoke scale: seconds, nothing meaningful")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    summary, runs = run_ablation(arguments.out, benchmarks=arguments.benchmarks, seeds=arguments.seeds,
                                 scale="smoke" if arguments.quick else "paper", n_generations=arguments.generations)
    write_atomically(arguments.out / "summary.csv", lambda path: summary.to_csv(path, index=False))
    write_atomically(arguments.out / "runs.csv", lambda path: runs.to_csv(path, index=False))
    print(runs.to_string(index=False))
    print(summary.to_string(index=False, float_format=lambda value: f"{value:.4g}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
