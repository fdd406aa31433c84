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
from gprl.cli.run import run_pipeline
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
                if (directory / "front_real.csv").is_file() and (directory / "history.csv").is_file():
                    logger.info("%s done already", directory)
                else:
                    first = not (shared / "model").is_dir()
                    settings = base.replace(seed=seed, **options)
                    run_pipeline(
                        settings, directory,
                        data_path=None if first else shared / "data.parquet",
                        model_path=None if first else shared / "model",
                        resume=(directory / "checkpoint.json").is_file(),
                        progress=False,
                    )
                    if first:  # the first run's data and model serve every other run
                        _share(directory, shared)
                fronts.append(_front_table(directory).assign(benchmark=benchmark.id, variant=variant, seed=seed))
                history = pd.read_csv(directory / "history.csv").iloc[1:]
                front = load_front(directory / "front.json")
                runs.append({"benchmark": benchmark.id, "variant": variant, "seed": seed,
                             "generations": int(history["generation"].max()) if len(history) else 0,
                             "front_size": len(front),
                             "median_seconds_per_generation": float(history["seconds"].median()),
                             "best_model_return": front.best().model_return})
    return summarise(pd.concat(fronts, ignore_index=True)), pd.DataFrame(runs)


def _share(directory: Path, shared: Path) -> None:
    """Copy the first run's data and model to ``shared`` (atomically: a half copy is never used)."""
    import shutil

    staging = shared.with_name(shared.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    shutil.copy2(directory / "data.parquet", staging / "data.parquet")
    shutil.copytree(directory / "model", staging / "model")
    staging.rename(shared)


def _front_table(directory: Path) -> pd.DataFrame:
    """One run's front: complexity, model return and a ``real_return_<protocol>`` per start protocol."""
    real = pd.read_csv(directory / "front_real.csv")
    table = real.pivot_table(index=["complexity", "model_return"], columns="start_states", values="real_return")
    table.columns = [f"real_return_{protocol}" for protocol in table.columns]
    return table.reset_index()


def summarise(fronts: pd.DataFrame) -> pd.DataFrame:
    """Per benchmark, variant and complexity level: medians over seeds of the best entry so far."""
    rows = []
    for (benchmark, variant), group in fronts.groupby(["benchmark", "variant"]):
        real_columns = [column for column in group.columns if column.startswith("real_return_")
                        and group[column].notna().any()]
        for level in sorted(group["complexity"].unique()):
            best = []
            for _, run in group.groupby("seed"):
                simpler = run[run["complexity"] <= level]
                if len(simpler):
                    best.append(simpler.loc[simpler["model_return"].idxmax()])
            picked = pd.DataFrame(best)
            rows.append({"benchmark": benchmark, "variant": variant, "complexity": level, "n_seeds": len(picked),
                         "median_model_return": float(picked["model_return"].median()),
                         **{f"median_{column}": float(picked[column].median()) for column in real_columns}})
    return pd.DataFrame(rows)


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
