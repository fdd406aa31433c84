"""Model uncertainty against the real-plant gap: GPRL's equations and the NN policy on an ensemble.

The paper's explanation of its results is that a neural-network policy exploits the world
model's errors and a short equation does so less. With an ensemble world model
(``gprl_plugins.ensemble``: K MLP models, each trained on a bootstrap resample of the data)
this becomes visible for one's own policies: where the members disagree on a policy's
return, its return rests on dynamics the data do not pin down. Per benchmark (MC, CPB):

1. collect the paper's batch data, fit a K-member ensemble; search on the members' mean;
2. score every front entry on each member (``member_returns`` in front.json) and on the
   real dynamics (held-out start states, the protocol the search used);
3. train the paper's NN policy by CMA-ES on the same ensemble mean and fitness, and score it
   the same two ways;
4. plot the real-plant gap (model return − real return) against the spread across members
   (standard deviation), one point per front entry and a star for the NN policy.

Writes ``OUT/<benchmark>/{model,front.json,front_real.csv,nn.json}``, ``OUT/points.csv`` and
``OUT/fig_gap_vs_spread.png``; a finished benchmark is skipped when the command is rerun::

    python examples/ensemble_uncertainty.py --out results/issue-10/uncertainty
    python examples/ensemble_uncertainty.py --quick --out /tmp/uncertainty     # seconds
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

import gprl
from gprl.atomic import write_atomically, write_json_atomically
from gprl.baselines.nn_policy import NeuralPolicyBaseline
from gprl.cli.run import real_scores
from gprl.envs.registry import get_benchmark
from gprl.models import load_model, make
from gprl.settings import experiment_settings

logger = logging.getLogger(__name__)


def run_benchmark(name: str, directory: Path, *, scale: str, members: int, nn_generations: int,
                  progress: bool | None) -> pd.DataFrame:
    """One benchmark's points: every front entry and the NN policy, model return, real return, spread."""
    benchmark = get_benchmark(name)
    settings = experiment_settings(benchmark.id, scale, seed=0)
    directory.mkdir(parents=True, exist_ok=True)
    points = directory / "points.csv"
    if points.is_file():
        return pd.read_csv(points)
    data_path = directory / "data.parquet"
    data = gprl.Transitions.load(data_path) if data_path.is_file() else \
        gprl.collect_transitions(benchmark.id, settings.n_transitions, seed=0, progress=progress)
    data.save(data_path)
    if (directory / "model").is_dir():
        model = load_model(directory / "model")
    else:
        model = make("ensemble", n_members=members, progress=progress, **settings.model_options()).fit(data)
        model.save(directory / "model")
    search = gprl.GPRL(**{**settings.search_options(), "checkpoint_every": 10**9}, progress=progress).fit(model, data)
    front = search.pareto_front_
    front.save(directory / "front.json")
    gamma = front.fitness_info["gamma"]
    real = real_scores(front, benchmark, settings, n_eval=settings.n_eval_start_states, data=data, progress=progress,
                       gamma=gamma)
    real.to_csv(directory / "front_real.csv", index=False)
    real = real[real["start_states"] == settings.start_states].set_index("complexity")["real_return"]
    rows = [{"benchmark": benchmark.slug, "policy": "GPRL", "complexity": entry.complexity,
             "model_return": entry.model_return, "real_return": float(real.loc[entry.complexity]),
             "member_spread": entry.member_spread, "member_returns": json.dumps(list(entry.member_returns))}
            for entry in front]

    nn = NeuralPolicyBaseline(n_generations=nn_generations, progress=progress).fit(model, data, search)
    nn_members = [nn.model_return(member, data, search) for member in model.members]
    nn_real = real_scores(nn.policy_, benchmark, settings, n_eval=settings.n_eval_start_states, data=data,
                          progress=progress, gamma=gamma)
    nn_real = float(nn_real.loc[nn_real["start_states"] == settings.start_states, "real_return"].iloc[0])
    rows.append({"benchmark": benchmark.slug, "policy": "NN", "complexity": nn.policy_.complexity(),
                 "model_return": nn.fitness_, "real_return": nn_real,
                 "member_spread": float(np.std(nn_members, ddof=1)), "member_returns": json.dumps(nn_members)})
    write_json_atomically(directory / "nn.json", {"fitness": nn.fitness_, "real_return": nn_real,
                                                  "member_returns": nn_members, "policy": nn.policy_.to_dict()})
    table = pd.DataFrame(rows)
    table["gap"] = table["model_return"] - table["real_return"]
    write_atomically(points, lambda path: table.to_csv(path, index=False))
    return table


def plot(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    benchmarks = list(dict.fromkeys(table["benchmark"]))
    figure, axes = plt.subplots(1, len(benchmarks), figsize=(5.5 * len(benchmarks), 4.2), squeeze=False)
    for ax, name in zip(axes[0], benchmarks):
        part = table[table["benchmark"] == name]
        gprl_points, nn_point = part[part["policy"] == "GPRL"], part[part["policy"] == "NN"]
        scatter = ax.scatter(gprl_points["member_spread"], gprl_points["gap"], c=gprl_points["complexity"],
                             cmap="viridis", s=36, label="GPRL front entries")
        ax.scatter(nn_point["member_spread"], nn_point["gap"], marker="*", s=260, color="crimson",
                   edgecolor="black", label="NN policy")
        figure.colorbar(scatter, ax=ax, label="complexity")
        ax.axhline(0.0, color="grey", linewidth=0.8)
        ax.set_xlabel("spread of the return across ensemble members (std)")
        ax.set_ylabel("model return − real return")
        ax.set_title(name)
        ax.legend(loc="best", fontsize=8)
    figure.tight_layout()
    write_atomically(path, lambda target: figure.savefig(target, dpi=120, format="png"))
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/issue-10/uncertainty"))
    parser.add_argument("--benchmarks", nargs="+", default=["mountain-car", "cart-pole"])
    parser.add_argument("--scale", default="quick", help="settings of gprl.settings (default: quick)")
    parser.add_argument("--members", type=int, default=5, help="ensemble members (default: 5)")
    parser.add_argument("--nn-generations", type=int, default=150, help="CMA-ES iterations of the NN policy")
    parser.add_argument("--quick", action="store_true", help="smoke scale, 3 members, 5 CMA-ES iterations")
    parser.add_argument("--no-progress", action="store_true")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    scale, members, generations = ("smoke", 3, 5) if arguments.quick else (arguments.scale, arguments.members,
                                                                            arguments.nn_generations)
    progress = False if arguments.no_progress else None
    tables = [run_benchmark(name, arguments.out / get_benchmark(name).slug, scale=scale, members=members,
                            nn_generations=generations, progress=progress) for name in arguments.benchmarks]
    table = pd.concat(tables, ignore_index=True)
    write_atomically(arguments.out / "points.csv", lambda path: table.to_csv(path, index=False))
    plot(table, arguments.out / "fig_gap_vs_spread.png")
    columns = ["benchmark", "policy", "complexity", "model_return", "real_return", "gap", "member_spread"]
    print(table[columns].to_string(index=False, float_format=lambda value: f"{value:.4g}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
