"""``gprl baseline nn-policy RUN``: the paper's NN policy on a run's own data, model and fitness.

The paper trains its NN policy "by model-based RL on the very same world models as applied
for GPRL" (§4). A ``gprl run`` directory holds exactly that -- the settings, the data and the
fitted model -- so the baseline is trained there, scored on the start states the run's
search used (its seed), evaluated on the real task like the run's front, and written next
to it::

    nn_policy.json          the trained net (weights, scaling, layout), its model fitness,
                            the complexity of its equivalent equation, the real-task scores
                            per start-state protocol, and the paper's numbers beside them
    nn_policy_history.csv   one row per CMA-ES iteration
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from gprl.atomic import write_json_atomically
from gprl.data import Transitions
from gprl.envs.registry import get_benchmark
from gprl.models import load_model
from gprl.settings import ExperimentSettings

FORMAT = "gprl-nn-policy/1"


@dataclass(frozen=True)
class BaselineResult:
    """What :func:`run_nn_baseline` wrote, and the numbers a summary needs."""

    path: Path
    record: dict[str, Any]

    def summary(self) -> str:
        record = self.record
        paper = record["paper"]
        sign = -1.0  # model fitness is a return; the paper reports penalties
        lines = [
            f"NN policy baseline -> {self.path} ({record['seconds']:.0f} s, {record['iterations']} CMA-ES iterations)",
            f"  model return {record['model_return']:.4g} (penalty {sign * record['model_return']:.4g}; "
            f"paper: {paper.get('nn_policy_penalty', 'n/a')})",
            f"  complexity of the equivalent equation {record['complexity']:g} (paper: {paper.get('nn_policy_complexity', 'n/a')})",
        ]
        lines += [f"  real return {row['real_return']:.4g} from {row['start_states']} starts"
                  + ("" if pd.isna(row["success_rate"]) else f", success rate {row['success_rate']:.3f}")
                  for row in record["real"]]
        return "\n".join(lines)


def run_nn_baseline(directory: str | Path, *, n_generations: int = 300, population_size: int | None = None,
                    seed: int = 0, progress: bool | None = None) -> BaselineResult:
    """Train, evaluate and save the NN-policy baseline of the run in ``directory``."""
    from gprl.baselines.nn_policy import NeuralPolicyBaseline
    from gprl.cli.run import real_scores
    from gprl.search.estimator import GPRL

    directory = Path(directory)
    settings = _run_settings(directory)
    benchmark = get_benchmark(settings.benchmark)
    data = Transitions.load(directory / "data.parquet")
    model = load_model(directory / "model")
    started = time.perf_counter()
    search = GPRL(**settings.search_options(), progress=False)
    baseline = NeuralPolicyBaseline(n_generations=n_generations, population_size=population_size, seed=seed,
                                    progress=progress).fit(model, data, search)
    scores = real_scores(baseline.policy_, benchmark, settings, n_eval=settings.n_eval_start_states, data=data,
                          progress=False, gamma=baseline.gamma_)
    record = {
        "format": FORMAT,
        "benchmark": benchmark.id,
        "baseline": baseline.get_params(),
        "model_return": baseline.fitness_,
        "complexity": baseline.policy_.complexity(),
        "iterations": len(baseline.history_),
        "horizon": baseline.horizon_, "gamma": baseline.gamma_, "per_step": baseline.per_step_,
        "n_start_states": len(baseline.start_states_),
        "real": [{"start_states": row.start_states, "real_return": float(row.real_return),
                  "success_rate": float(row.success_rate)} for row in scores.itertuples()],
        "paper": dict(benchmark.paper_numbers),
        "seconds": time.perf_counter() - started,
        "policy": baseline.policy_.to_dict(),
    }
    baseline.history_.to_csv(directory / "nn_policy_history.csv", index=False)
    path = write_json_atomically(directory / "nn_policy.json", record)
    return BaselineResult(Path(path), record)


def _run_settings(directory: Path) -> ExperimentSettings:
    config = directory / "config.json"
    missing = [name for name in ("config.json", "data.parquet", "model") if not (directory / name).exists()]
    if missing:
        raise FileNotFoundError(f"{directory} is not a gprl run directory: it lacks {', '.join(missing)} "
                                "(make one with gprl run BENCHMARK --out DIR).")
    return ExperimentSettings.from_dict(json.loads(config.read_text(encoding="utf-8")))
