"""``gprl run``: collect data, fit a world model, search policies, evaluate them for real.

Everything a run makes goes into one run directory, written as it is made, so a killed run
loses nothing and ``--resume`` continues the search from its last checkpoint::

    config.json        the RunConfig (dataclasses.asdict)
    data.parquet       the batch transitions
    model/             the world model (weights-only torch file + JSON)
    checkpoint.json    the search state (every few generations)
    history.csv        one row per generation
    front_history.csv  best fitness per complexity per generation
    front.json         the Pareto front (gprl-front/1)
    front_real.csv     the front's returns on the real dynamics from fresh start states, for
                       both start-state protocols ("initial" and "data"; the IB has only "data")
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from gprl.search.estimator import GPRL
from gprl.atomic import write_json_atomically
from gprl.data import Transitions, collect_transitions
from gprl.evaluation import evaluate
from gprl.models import load_model, make

logger = logging.getLogger(__name__)

MOUNTAIN_CAR = "gprl/MountainCar-v0"
CART_POLE = "gprl/CartPole-v0"
INDUSTRIAL_BENCHMARK = "gprl/IndustrialBenchmark-v0"

# Settings per benchmark and scale. "paper" is the GPRL paper's; "quick" finishes in minutes.
_SCALES: dict[tuple[str, str], dict[str, Any]] = {
    (MOUNTAIN_CAR, "quick"): {"population_size": 100, "n_generations": 40, "n_start_states": 1000},
    (MOUNTAIN_CAR, "paper"): {"population_size": 100, "n_generations": 200, "n_start_states": 1000},
    (CART_POLE, "quick"): {"population_size": 200, "n_generations": 30, "n_start_states": 300, "start_states": "data"},
    (CART_POLE, "paper"): {"population_size": 1000, "n_generations": 1000, "n_start_states": 1000, "start_states": "data"},
    (INDUSTRIAL_BENCHMARK, "quick"): {
        "population_size": 30, "n_generations": 5, "n_start_states": 50, "start_states": "data",
        "n_eval_start_states": 10, "n_transitions": 20_000,
    },
    (INDUSTRIAL_BENCHMARK, "paper"): {
        "population_size": 1000, "n_generations": 1000, "n_start_states": 1000, "start_states": "data",
        "n_eval_start_states": 100,
    },
}


@dataclass(frozen=True)
class RunConfig:
    """One GPRL run: data, model, search and evaluation settings."""

    benchmark: str = MOUNTAIN_CAR
    scale: str = "quick"
    seed: int = 0
    n_transitions: int | None = None  # None: the paper's data-set size
    world_model: str = "mlp"
    population_size: int = 100
    n_generations: int = 40
    n_start_states: int = 1000
    start_states: str = "initial"
    max_seconds: float | None = None
    checkpoint_every: int = 5
    n_eval_start_states: int = 1000

    @classmethod
    def for_benchmark(cls, benchmark: str, *, scale: str = "quick", seed: int = 0) -> RunConfig:
        """The built-in settings of ``benchmark`` at ``scale`` ("quick" or "paper")."""
        if (benchmark, scale) not in _SCALES:
            known = sorted({name for name, _ in _SCALES})
            raise ValueError(f"no built-in run settings for {benchmark!r} at scale {scale!r}; benchmarks: {', '.join(known)}.")
        settings = dict(_SCALES[benchmark, scale])
        if benchmark == INDUSTRIAL_BENCHMARK:
            settings.setdefault("world_model", "recurrent")
        return cls(benchmark=benchmark, scale=scale, seed=seed, **settings)

    def replace(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` applied (unknown field names are refused)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class RunResult:
    """Where a run wrote its results, and the tables a summary needs."""

    directory: Path
    front_scores: pd.DataFrame
    history: pd.DataFrame
    seconds: float

    def summary(self) -> str:
        """The readable front, with model and real returns."""
        table = self.front_scores.to_string(index=False, float_format=lambda value: f"{value:.4g}")
        last = self.history.iloc[-1]
        return (
            f"GPRL run in {self.directory} ({self.seconds:.0f} s, {int(last['generation'])} generations)\n"
            f"Pareto front (model_return: on the world model; real_return/success_rate: on the real "
            f"dynamics from fresh start states):\n{table}"
        )


def run_pipeline(
    config: RunConfig,
    directory: str | Path,
    *,
    data_path: str | Path | None = None,
    model_path: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
) -> RunResult:
    """Run (or resume) the whole GPRL pipeline into ``directory``."""
    started = time.perf_counter()
    directory = Path(directory)
    if resume:
        config = _resume_config(directory, config)
    elif (directory / "checkpoint.json").exists():
        raise ValueError(f"{directory} already holds a run; pass --resume to continue it or --out for a new one.")
    directory.mkdir(parents=True, exist_ok=True)
    write_json_atomically(directory / "config.json", dataclasses.asdict(config))

    data = _data(config, directory, data_path, resume)
    model = _model(config, directory, data, model_path, resume)
    search = GPRL(
        population_size=config.population_size,
        n_generations=config.n_generations,
        n_start_states=config.n_start_states,
        start_states=config.start_states,
        max_seconds=config.max_seconds,
        checkpoint_path=directory / "checkpoint.json",
        checkpoint_every=config.checkpoint_every,
        seed=config.seed,
        progress=progress,
    ).fit(model, data, resume=resume)
    result = search.result_
    result.history.to_csv(directory / "history.csv", index=False)
    result.front_history.to_csv(directory / "front_history.csv", index=False)
    result.save_front(directory / "front.json", benchmark=config.benchmark, actions=tuple(model.action_names),
                      action_low=tuple(model.action_low), action_high=tuple(model.action_high))
    # Spec §5: report both start-state protocols where both exist (the IB has only data states).
    protocols = ("data",) if config.benchmark == INDUSTRIAL_BENCHMARK else ("initial", "data")
    scores = pd.concat(
        [
            evaluate(
                result.front,
                config.benchmark,
                n_start_states=config.n_eval_start_states,
                start_states=protocol,
                transitions=data,
                seed=config.seed + 1_000_003,  # never the search's start states
                env_kwargs=data.env_kwargs if config.benchmark != INDUSTRIAL_BENCHMARK else None,
            ).assign(start_states=protocol)
            for protocol in protocols
        ],
        ignore_index=True,
    )
    scores.to_csv(directory / "front_real.csv", index=False)
    return RunResult(directory, scores, result.history, time.perf_counter() - started)


def _resume_config(directory: Path, config: RunConfig) -> RunConfig:
    path = directory / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"--resume: {directory} holds no config.json; is it a run directory?")
    saved = RunConfig(**json.loads(path.read_text(encoding="utf-8")))
    # Only how long to run may change on resume; everything else must match the original.
    return saved.replace(n_generations=max(saved.n_generations, config.n_generations), max_seconds=config.max_seconds)


def _data(config: RunConfig, directory: Path, data_path: str | Path | None, resume: bool) -> Transitions:
    target = directory / "data.parquet"
    if resume and target.is_file():
        return Transitions.load(target)
    if data_path is not None:
        data = Transitions.load(data_path)
        if data.benchmark not in (None, config.benchmark):
            raise ValueError(f"{data_path} holds {data.benchmark} data, but the run is for {config.benchmark}.")
    else:
        logger.info("collecting %s data", config.benchmark)
        data = collect_transitions(config.benchmark, config.n_transitions, seed=config.seed, progress=True)
    data.save(target)
    return data


def _model(config: RunConfig, directory: Path, data: Transitions, model_path: str | Path | None, resume: bool) -> Any:
    target = directory / "model"
    if resume and target.is_dir():
        return load_model(target)
    if model_path is not None:
        model = load_model(model_path)
    else:
        logger.info("fitting the %s world model", config.world_model)
        model = make(config.world_model, seed=config.seed).fit(data)
    model.save(target)
    return model
