"""``gprl baseline nn-policy|sr RUN``: the paper's baselines on a run's own data, model and fitness.

The paper trains its NN policy "by model-based RL on the very same world models as applied
for GPRL" (§4). A ``gprl run`` directory holds exactly that -- the settings, the data and the
fitted model -- so the baseline is trained there, scored on the start states the run's
search used (its seed), evaluated on the real task like the run's front, and written next
to it::

    nn_policy.json          the trained net (weights, scaling, layout), its model fitness,
                            the complexity of its equivalent equation, the real-task scores
                            per start-state protocol, and the paper's numbers beside them
    nn_policy_history.csv   one row per CMA-ES iteration

``gprl baseline sr RUN`` then imitates that net by symbolic regression (§4, Fig. 2 (C)):
D̂ is the net's states and actions on the model (:mod:`gprl.baselines.imitation`), one
:class:`~gprl.SymbolicRegressor` runs per action, and per-action fronts are combined per total
complexity to minimise the summed error (the paper's IB procedure, §5). Every combined entry
is then scored like an equation: on the model (the run's fitness) and on the real task::

    sr_regression.csv       per action the regression front: complexity, error, expression
    sr_front.json           the combined policies as a front (gprl-front/1; model returns)
    sr_front_real.csv       their real-task scores, as front_real.csv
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
    """What :func:`run_nn_baseline` or :func:`run_sr_baseline` wrote, and the numbers a summary needs."""

    path: Path
    record: dict[str, Any]

    def summary(self) -> str:
        record = self.record
        if record.get("baseline") == "sr":
            rows = "\n".join(f"  complexity {row['complexity']:g}: regression error {row['regression_error']:.4g}, "
                             f"model return {row['model_return']:.4g}" for row in record["front"])
            best = ", ".join(f"{value:.4g} ({protocol} starts)" for protocol, value in record["best_real"].items())
            return (f"symbolic-regression baseline -> {self.path} ({record['seconds']:.0f} s; population "
                    f"{record['population_size']}, {record['n_generations']} generations, {record['n_samples']} samples)\n"
                    f"{rows}\n  best real return: {best}")
        paper = record["paper"]
        lines = [  # model fitness is a return; the paper reports penalties (-return)
            f"NN policy baseline -> {self.path} ({record['seconds']:.0f} s, {record['iterations']} CMA-ES iterations)",
            f"  model return {record['model_return']:.4g} (penalty {-record['model_return']:.4g}; "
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
    return ExperimentSettings.read(config)


def run_sr_baseline(directory: str | Path, *, population_size: int | None = None, n_generations: int | None = None,
                    n_samples: int | None = None, seed: int = 0, progress: bool | None = None) -> BaselineResult:
    """Imitate the run's NN policy (``nn_policy.json``) by symbolic regression; save and score the front."""
    import dataclasses

    import numpy as np

    from gprl.baselines.imitation import imitation_data
    from gprl.baselines.networks import NeuralPolicy
    from gprl.cli.run import real_scores
    from gprl.front import FrontEntry
    from gprl.gp.individual import tree_from_prefix_string
    from gprl.policy import Policy
    from gprl.regression import SymbolicRegressor
    from gprl.search.estimator import GPRL
    from gprl.search.inputs import policy_inputs
    from gprl.search.loop import SearchRun
    from gprl.settings import sr_settings

    directory = Path(directory)
    settings = _run_settings(directory)
    if not (directory / "nn_policy.json").is_file():
        raise FileNotFoundError(f"{directory} holds no nn_policy.json; train the NN policy first: "
                                f"gprl baseline nn-policy {directory}")
    nn_record = json.loads((directory / "nn_policy.json").read_text(encoding="utf-8"))
    policy = NeuralPolicy.from_dict(nn_record.get("policy") or {})
    benchmark = get_benchmark(settings.benchmark)
    data = Transitions.load(directory / "data.parquet")
    model = load_model(directory / "model")
    run = SearchRun(GPRL(**settings.search_options(), progress=False), model, data, None)
    defaults = sr_settings(benchmark, settings.scale)
    population_size = population_size or defaults["population_size"]
    n_generations = n_generations or defaults["n_generations"]
    n_samples = n_samples or defaults["n_samples"]
    started = time.perf_counter()
    observations, actions = imitation_data(model, policy, n_samples=n_samples, horizon=run.horizon,
                                           protocol=settings.start_states, physics=run.physics, transitions=data,
                                           seed=seed)
    inputs = policy_inputs(observations, run.normalization)
    fronts, tables = [], []
    checkpoints, search_seconds = directory / "sr_checkpoints", 0.0
    for index, name in enumerate(model.action_names):
        # Table 2's SR populations outlast a working session: each action's search checkpoints
        # and a rerun continues it (the checkpoint holds a digest of D̂, which is deterministic).
        checkpoints.mkdir(exist_ok=True)
        regressor = SymbolicRegressor(population_size=population_size, n_generations=n_generations, seed=seed + index,
                                      output_bounds=(float(model.action_low[index]), float(model.action_high[index])),
                                      checkpoint_path=str(checkpoints / f"{name}.json"), resume=True,
                                      progress=progress).fit(pd.DataFrame(inputs, columns=run.variables), actions[:, index])
        fronts.append([(float(level), float(error), regressor.trees_[level])
                       for level, error in zip(regressor.pareto_front_["complexity"], regressor.pareto_front_["error"])])
        tables.append(regressor.pareto_front_.assign(action=name))
        search_seconds += float(regressor.history_["seconds"].sum())  # its generations in every invocation
    combined = combine_fronts(fronts)
    individuals = [[tree_from_prefix_string(text, run.primitive_set) for text in trees] for _, _, trees in combined]
    model_returns = run.fitness(individuals)
    template = run.pareto_front()
    options = {"action_low": template.action_low, "action_high": template.action_high, "history": template.history,
               "normalization": template.normalization, "action_names": template.actions}
    entries = [FrontEntry(level, float(value), Policy.from_tree(individual, run.primitive_set, **options))
               for (level, _, _), individual, value in zip(combined, individuals, model_returns)]
    front = dataclasses.replace(template, entries=tuple(entries))
    front.save(directory / "sr_front.json")
    pd.concat(tables, ignore_index=True).to_csv(directory / "sr_regression.csv", index=False)
    scores = real_scores(front, benchmark, settings, n_eval=settings.n_eval_start_states, data=data, progress=False,
                         gamma=run.gamma)
    scores.to_csv(directory / "sr_front_real.csv", index=False)
    record = {
        "baseline": "sr", "population_size": population_size, "n_generations": n_generations,
        "n_samples": n_samples, "seconds": time.perf_counter() - started, "search_seconds": search_seconds,
        "front": [{"complexity": level, "regression_error": error, "model_return": float(value)}
                  for (level, error, _), value in zip(combined, model_returns)],
        "best_real": {protocol: float(group["real_return"].max()) for protocol, group in scores.groupby("start_states")},
    }
    write_json_atomically(directory / "sr_summary.json", record)
    return BaselineResult(directory / "sr_front.json", record)


def combine_fronts(fronts: list[list[tuple[float, float, str]]]) -> list[tuple[float, float, tuple[str, ...]]]:
    """One policy per total complexity from per-action fronts ``(complexity, error, tree)``:
    the combination of least summed error, kept where it beats every simpler one."""
    best: dict[float, tuple[float, tuple[str, ...]]] = {0.0: (0.0, ())}
    for front in fronts:
        grown: dict[float, tuple[float, tuple[str, ...]]] = {}
        for level, (error, trees) in best.items():
            for complexity, entry_error, tree in front:
                key, value = level + complexity, (error + entry_error, (*trees, tree))
                if key not in grown or value[0] < grown[key][0]:
                    grown[key] = value
        best = grown
    combined, lowest = [], float("inf")
    for level in sorted(best):
        error, trees = best[level]
        if error < lowest:
            lowest = error
            combined.append((level, error, trees))
    return combined
