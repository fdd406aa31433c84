"""``gprl evaluate RUN_DIR``: a run's front scored on the real task while the run goes on.

A paper-scale search runs for hours or days (the IB's 1,000 generations: about ten hours
here), and whether its equations already beat a baseline on the real plant is the question
one wants answered on the way. This rebuilds the Pareto front of the run's latest
checkpoint (the hall of fame it holds; no generation is run) and scores it exactly as
``gprl run`` scores a finished front: the run's evaluation start states, protocols and seed,
with the reference policies beside it. A finished run's own ``front.json`` is scored instead.

Nothing in the run directory is written, so this is safe beside the live run: the checkpoint
is read through a private copy (its writes are atomic renames, so the copy is whole), and
the checkpoint is parsed, never unpickled.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from gprl.front import ParetoFront, load_front
from gprl.settings import ExperimentSettings

__all__ = ["RunFront", "baseline_lines", "run_front", "score_run_front"]

MAX_BASELINE_BYTES = 64 << 20  # an IB nn_policy.json is ~0.25 MB; bound what a file may make us read


@dataclass(frozen=True)
class RunFront:
    """A run's front now, and where in the search it comes from."""

    front: ParetoFront
    generation: int
    n_generations: int
    finished: bool
    settings: ExperimentSettings
    data: Any  # the run's Transitions (their data start states)

    def heading(self, directory: Path) -> str:
        if self.finished:
            return f"{directory}: the finished run's front ({self.generation} generations)"
        return (f"{directory}: front of the latest checkpoint, generation {self.generation} of "
                f"{self.n_generations} (the run is not finished; its front may still improve)")


def run_inputs(directory: Path) -> tuple[Path, Path]:
    """The run's data file and model: its own copies, or the experiment's shared ones
    (a clone of committed results of ``gprl reproduce`` holds only the latter)."""
    for place in (directory, directory.parent / "shared"):
        if (place / "data.parquet").is_file() and (place / "model").is_dir():
            return place / "data.parquet", place / "model"
    raise FileNotFoundError(f"{directory} has no data.parquet and model/ (nor has {directory.parent / 'shared'}); "
                            "its front cannot be scored without the data and world model it was searched on.")


def run_front(directory: str | Path) -> RunFront:
    """The front of the run in ``directory``: ``front.json`` when finished, else its checkpoint's.

    Raises:
        FileNotFoundError: not a run directory, or one with neither a front nor a checkpoint.
    """
    from gprl.cli.run_directory import run_finished
    from gprl.data import Transitions
    from gprl.models import load_model
    from gprl.search.checkpoint import read_checkpoint
    from gprl.search.estimator import GPRL

    directory = Path(directory)
    if not (directory / "config.json").is_file():
        raise FileNotFoundError(f"{directory} holds no config.json; is it a gprl run directory?")
    settings = ExperimentSettings.read(directory)
    data_path, model_path = run_inputs(directory)
    data = Transitions.load(data_path, benchmark=settings.benchmark)
    if run_finished(directory) and (directory / "front.json").is_file():
        front = load_front(directory / "front.json")
        return RunFront(front, settings.n_generations, settings.n_generations, True, settings, data)
    if not (directory / "checkpoint.json").is_file():
        raise FileNotFoundError(f"{directory} holds neither a finished front nor a checkpoint.json to score.")
    with tempfile.TemporaryDirectory(prefix="gprl-front-") as scratch:
        copy = Path(scratch) / "checkpoint.json"
        shutil.copyfile(directory / "checkpoint.json", copy)
        generation = int(read_checkpoint(copy)["generation"])
        # n_generations = the checkpoint's generation: restored, then finished at once
        search = GPRL(**{**settings.search_options(), "n_generations": generation}, checkpoint_path=copy,
                      progress=False).fit(load_model(model_path), data, resume=True)
    return RunFront(search.pareto_front_, generation, settings.n_generations, False, settings, data)


def score_run_front(current: RunFront, *, progress: bool | None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The front's real scores and the reference policies', as ``gprl run`` computes them."""
    from gprl.cli.run import real_scores, reference_scores
    from gprl.envs.registry import get_benchmark

    benchmark = get_benchmark(current.settings.benchmark)  # a name from a file: resolved, never imported
    options = {"n_eval": current.settings.n_eval_start_states, "data": current.data, "progress": progress,
               "gamma": current.front.fitness_info["gamma"]}
    scores = real_scores(current.front, benchmark, current.settings, **options)
    return scores, reference_scores(current.front, benchmark, current.settings, **options)


def baseline_lines(directory: Path, settings: ExperimentSettings) -> list[str]:
    """The real scores of the experiment's baselines beside the run (``gprl reproduce``'s
    ``baselines/``), where they were scored on the run's own real start states."""
    baselines = directory.parent / "baselines"
    if not (baselines / "config.json").is_file():
        return []
    if ExperimentSettings.read(baselines).evaluation_seed() != settings.evaluation_seed():
        return ["  (the baselines beside this run were scored on other real start states; not compared)"]
    lines = []
    nn, sr = _record(baselines / "nn_policy.json"), _record(baselines / "sr_summary.json")
    if nn is not None:
        real = ", ".join(f"{row['real_return']:.4g} ({row['start_states']} starts)" for row in nn.get("real", []))
        lines.append(f"  NN policy baseline: {real} (model {nn['model_return']:.4g}, complexity {nn['complexity']})")
    if sr is not None:
        best = ", ".join(f"{value:.4g} ({protocol} starts)" for protocol, value in sr.get("best_real", {}).items())
        lines.append(f"  symbolic regression baseline, best of its front: {best}")
    return lines


def _record(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    if path.stat().st_size > MAX_BASELINE_BYTES:
        raise ValueError(f"{path}: {path.stat().st_size} bytes is too large for a baseline record.")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: not a readable baseline record ({error}).") from error
