"""``gprl run``: collect data, fit a world model, search policies, evaluate them on the real task.

Everything a run makes goes into one run directory, written as it is made, so a killed run
loses nothing and ``--resume`` continues the search from its last checkpoint::

    config.json        the ExperimentSettings (gprl.settings)
    data.parquet       the batch transitions
    model/             the world model (weights-only torch file + JSON)
    checkpoint.json    the search state (every few generations); small enough to commit
    checkpoint.cache.json  its fitness cache (optional on resume: gprl.search.checkpoint)
    history.csv        one row per generation
    front_history.csv  best fitness per complexity per generation
    front.json         the Pareto front (gprl-front/1, docs/front-format.md)
    front_real.csv     the front's returns on the real task from fresh start states, for
                       every start-state protocol the benchmark reports (its registry entry);
                       ``real_return_quality``: the same rollouts under the paper's other γ
                       reading, q^{1/(T−1)} with q = 0.05 (pure-physics benchmarks)
    zero_action_real.csv  the same for the policy that always acts 0: the bar an equation
                       must clear to be worth deploying
    reference_real.csv the zero action, the benchmark's simple controllers and, where start
                       states are already absorbed, the floor no policy can beat
                       (:mod:`gprl.cli.references`), on the same start states
"""

from __future__ import annotations

import inspect
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gprl.atomic import write_json_atomically
from gprl.cli.run_directory import INPUTS_FILE, RunLock, check_resume, record_data_values, record_inputs
from gprl.data import Transitions, collect_transitions
from gprl.envs.registry import Benchmark, get_benchmark
from gprl.evaluation import evaluate
from gprl.front import ParetoFront
from gprl.models import load_model, make, model_class
from gprl.policy import Policy
from gprl.search.estimator import GPRL
from gprl.settings import ExperimentSettings

logger = logging.getLogger(__name__)

PAPER_QUALITY = 0.05  # the paper's q: real returns are also reported under γ = q^{1/(T−1)}


@dataclass(frozen=True)
class RunResult:
    """Where a run wrote its results, and the tables a summary needs."""

    directory: Path
    front_scores: pd.DataFrame
    history: pd.DataFrame
    seconds: float
    zero_action_scores: pd.DataFrame | None = None
    reference_scores: pd.DataFrame | None = None
    benchmark: Any = None

    def summary(self) -> str:
        """The readable front, with model and real returns, and the zero action's for reference."""
        table = self.front_scores.to_string(index=False, float_format=lambda value: f"{value:.4g}")
        last = self.history.iloc[-1]
        lines = [
            f"GPRL run in {self.directory} ({self.seconds:.0f} s, {int(last['generation'])} generations)",
            "Pareto front (model_return: on the world model; real_return/success_rate: on the real "
            "task from fresh start states"
            + ("; member_spread: std of the return across the ensemble's members" if "member_spread" in
               self.front_scores else "") + f"):\n{table}",
        ]
        if self.reference_scores is not None and self.benchmark is not None:
            from gprl.cli.references import reference_lines

            lines.append("For reference, real returns on the same start states:")
            lines.extend(reference_lines(self.reference_scores, self.benchmark))
        elif self.zero_action_scores is not None:
            zero = ", ".join(f"{row.real_return:.4g} ({row.start_states} starts)" for row in self.zero_action_scores.itertuples())
            lines.append(f"The zero action's real return, for reference: {zero}")
        return "\n".join(lines)


def run_pipeline(
    settings: ExperimentSettings,
    directory: str | Path,
    *,
    data_path: str | Path | None = None,
    model_path: str | Path | None = None,
    resume: bool = False,
    progress: bool | None = None,
    backend: Any = None,
    data: Transitions | None = None,
    model: Any = None,
    data_options: Mapping[str, Any] | None = None,
) -> RunResult:
    """Run (or resume) the whole GPRL pipeline into ``directory``.

    ``data`` and ``model`` given as objects (e.g. from Ray's object store) are used like
    ``data_path`` and ``model_path``: saved into the run directory, not collected or fitted.
    ``data_options`` are keyword arguments of :meth:`Transitions.load` for ``data_path`` (a
    file from another tool: ``columns=ColumnLayout(...)``, ``action_low``, ...); the file is
    read as data of the run's benchmark.
    ``backend`` runs the search's rollouts there (:mod:`gprl.distributed`); it does not
    change the results and is not part of ``config.json``.
    """
    started = time.perf_counter()
    directory = Path(directory)
    benchmark = get_benchmark(settings.benchmark)
    benchmark.checked_horizon(settings.horizon)  # an env without T or γ fails here, before any work
    benchmark.checked_gamma(settings.gamma)
    with RunLock(directory):
        return _run_locked(settings, directory, benchmark, started, data_path=data_path, model_path=model_path,
                           resume=resume, progress=progress, backend=backend, data=data, model=model,
                           data_options=data_options or {})


def _run_locked(settings: ExperimentSettings, directory: Path, benchmark: Any, started: float, *,
                data_path: str | Path | None, model_path: str | Path | None, resume: bool, progress: bool | None,
                backend: Any, data: Transitions | None, model: Any, data_options: Mapping[str, Any]) -> RunResult:
    """:func:`run_pipeline` while it holds the directory's lock."""
    if resume:
        settings = _resume_settings(directory, settings, data_path, model_path)
    elif (directory / "checkpoint.json").exists() or (directory / "config.json").exists():
        raise ValueError(f"{directory} already holds a run; pass --resume to continue it or --out for a new one.")
    else:  # read the files given before the directory holds a run: a bad one leaves nothing behind
        if data is None and data_path is not None:
            data = _given_data(settings, data_path, data_options)
        if model is None and model_path is not None:
            model = load_model(model_path)
            if data is not None:
                check_model_matches_data(model, data, str(model_path))
    directory.mkdir(parents=True, exist_ok=True)
    write_json_atomically(directory / "config.json", settings.to_dict())

    data = _data(settings, directory, data_path, resume, progress, given=data, options=data_options)
    model = _model(settings, directory, data, model_path, resume, progress, given=model)
    if not (directory / INPUTS_FILE).is_file():
        record_inputs(directory, data_path=None if data_path is None else Path(data_path),
                      model_path=None if model_path is None else Path(model_path))
    else:
        record_data_values(directory)  # a run recorded before gprl kept its data's values digest
    resume_search = resume and (directory / "checkpoint.json").is_file()  # killed before its first checkpoint: start it
    search = GPRL(
        **settings.search_options(),
        checkpoint_path=directory / "checkpoint.json",
        progress=progress,
        backend=backend if backend is not None else "local",
    ).fit(model, data, resume=resume_search)
    search.history_.to_csv(directory / "history.csv", index=False)
    search.front_history_.to_csv(directory / "front_history.csv", index=False)
    front = search.pareto_front_
    front.save(directory / "front.json")
    scores, zero, references = write_real_tables(directory, front, benchmark, settings, data, progress=progress)
    return RunResult(directory, scores, search.history_, time.perf_counter() - started, zero, references, benchmark)


def write_real_tables(directory: Path, front: ParetoFront, benchmark: Any, settings: ExperimentSettings,
                      data: Transitions, *, progress: bool | None) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Score ``front`` and the reference policies on the real task, from the start states of
    ``settings.evaluation_seed()``, into ``front_real.csv``, ``zero_action_real.csv`` and
    ``reference_real.csv`` (in that order; the last one written marks a finished run)."""
    # Real returns use the search's own discount (the benchmark's, --gamma's or --quality's).
    options = {"n_eval": settings.n_eval_start_states, "data": data, "progress": progress,
               "gamma": front.fitness_info["gamma"]}
    scores = real_scores(front, benchmark, settings, **options)
    if front.has_member_returns:  # an ensemble model: how far its members disagree on each entry
        spreads = {entry.complexity: entry.member_spread for entry in front}
        scores.insert(list(scores.columns).index("model_return") + 1, "member_spread", scores["complexity"].map(spreads))
    scores.to_csv(directory / "front_real.csv", index=False)
    references = reference_scores(front, benchmark, settings, **options)
    zero = references[references["policy"] == "zero action"].drop(columns="policy")
    zero.to_csv(directory / "zero_action_real.csv", index=False)
    references.to_csv(directory / "reference_real.csv", index=False)
    return scores, zero, references


def reference_scores(front: ParetoFront, benchmark: Any, settings: ExperimentSettings, *, n_eval: int,
                     data: Transitions, progress: bool | None, gamma: float) -> pd.DataFrame:
    """Real scores of the reference policies, plus the floor where starts are already absorbed."""
    from gprl.cli.references import reference_policies, return_floor

    parts = [real_scores(policy, benchmark, settings, n_eval=n_eval, data=data, progress=progress, gamma=gamma)
             .assign(policy=name) for name, policy in reference_policies(front, benchmark).items()]
    table = pd.concat(parts, ignore_index=True).drop(columns=["complexity", "model_return", "expression"])
    if benchmark.kind == "physics":
        physics = benchmark.make_physics(**(data.env_kwargs or {}))
        for protocol in benchmark.evaluation_protocols:
            floor = return_floor(benchmark, physics, protocol=protocol, n=n_eval, transitions=data,
                                 seed=settings.evaluation_seed(),
                                 horizon=settings.horizon or physics.horizon, gamma=gamma)
            if floor is not None:
                table.loc[len(table)] = {"real_return": floor, "success_rate": float("nan"), "start_states": protocol,
                                         "policy": "floor (no policy does better)"}
    return table[[column for column in ("policy", "start_states", "real_return", "real_return_quality", "success_rate")
                  if column in table.columns]]


def real_scores(
    policies: ParetoFront | Policy, benchmark: Any, settings: ExperimentSettings, *, n_eval: int,
    data: Transitions, progress: bool | None, gamma: float,
) -> pd.DataFrame:
    """Real-task scores for every start-state protocol the benchmark reports."""
    return pd.concat(
        [
            evaluate(
                policies,
                benchmark,
                n_start_states=n_eval,
                start_states=protocol,
                transitions=data,
                seed=settings.evaluation_seed(),
                horizon=settings.horizon,
                gamma=gamma,
                env_kwargs=data.env_kwargs if benchmark.kind == "physics" else None,
                progress=progress,
                quality=PAPER_QUALITY,
            ).assign(start_states=protocol)
            for protocol in benchmark.evaluation_protocols
        ],
        ignore_index=True,
    )


def _resume_settings(directory: Path, settings: ExperimentSettings, data_path: str | Path | None,
                     model_path: str | Path | None) -> ExperimentSettings:
    path = directory / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"--resume: {directory} holds no config.json; is it a run directory?")
    saved = ExperimentSettings.read(path)
    # Only how long to run and where to evaluate may change on resume; the rest must match the original.
    check_resume(directory, settings.to_dict(), saved.to_dict(), data_path=None if data_path is None else Path(data_path),
                 model_path=None if model_path is None else Path(model_path))
    return saved.replace(n_generations=max(saved.n_generations, settings.n_generations), max_seconds=settings.max_seconds,
                         eval_seed=saved.eval_seed if settings.eval_seed is None else settings.eval_seed)


def _data(
    settings: ExperimentSettings, directory: Path, data_path: str | Path | None, resume: bool, progress: bool | None,
    *, given: Transitions | None = None, options: Mapping[str, Any] | None = None,
) -> Transitions:
    target = directory / "data.parquet"
    if resume and target.is_file():
        return Transitions.load(target)
    if given is not None or data_path is not None:
        data = given if given is not None else _given_data(settings, data_path, options or {})
        if data.benchmark not in (None, settings.benchmark):
            raise ValueError(f"the data given hold {data.benchmark} data, but the run is for {settings.benchmark}.")
    else:
        logger.info("collecting %s data", settings.benchmark)
        data = collect_transitions(settings.benchmark, settings.n_transitions, seed=settings.seed, progress=progress)
    data.save(target)
    return data


def _given_data(settings: ExperimentSettings, data_path: str | Path, options: Mapping[str, Any]) -> Transitions:
    """``--data`` read as data of the run's benchmark."""
    data = Transitions.load(data_path, **options, benchmark=settings.benchmark)
    if data.benchmark not in (None, settings.benchmark):
        raise ValueError(f"{data_path} holds {data.benchmark} data, but the run is for {settings.benchmark}.")
    return data


def _model(
    settings: ExperimentSettings,
    directory: Path,
    data: Transitions,
    model_path: str | Path | None,
    resume: bool,
    progress: bool | None,
    *,
    given: Any = None,
) -> Any:
    target = directory / "model"
    if resume and target.is_dir():
        return load_model(target)
    if given is not None or model_path is not None:
        model = given if given is not None else load_model(model_path)
        check_model_matches_data(model, data, str(model_path) if model_path is not None else "the model given")
    else:
        logger.info("fitting the %s world model", settings.world_model)
        options = world_model_options(settings.world_model, data, settings.model_options(), progress=progress)
        model = make(settings.world_model, **options).fit(data)
        check_finite_predictions(model, data)
    model.save(target)
    return model


def check_finite_predictions(model: Any, data: Transitions) -> None:
    """Refuse a model whose one-step predictions on held-out data are NaN or infinite: saved,
    it would give every policy the invalid fitness and a run that says nothing."""
    errors = getattr(model, "generalisation_errors_", None)
    if errors is None or "rmse" not in getattr(errors, "columns", ()):
        return
    bad = errors[~np.isfinite(errors["rmse"].to_numpy(dtype=float))]
    if len(bad):
        column = "variable" if "variable" in bad.columns else bad.columns[0]
        largest = float(np.nanmax(np.abs(data.states))) if len(data) else float("nan")
        raise ValueError(f"the fitted model predicts NaN or infinity for {', '.join(map(str, bad[column].tolist()[:6]))} "
                         f"on held-out episodes (the data's largest |state| is {largest:.3g}); rescale the data "
                         "to moderate magnitudes and fit again. Nothing was saved.")


def check_model_matches_data(model: Any, data: Transitions, source: str) -> None:
    """A model trained on other variables, actions or another benchmark would be misread silently."""
    for label in ("state_names", "action_names"):
        trained, given = tuple(getattr(model, label, ())), tuple(getattr(data, label))
        if trained != given:
            raise ValueError(f"{source} was trained on {label} ({', '.join(trained[:8])}) but the data has "
                             f"({', '.join(given[:8])}); fit a model on this data (leave out --model) or pass its data.")
    trained_on = getattr(model, "benchmark", None)
    if trained_on is not None and data.benchmark is not None and trained_on != data.benchmark:
        raise ValueError(f"{source} was trained on {trained_on} data, but the data is {data.benchmark}'s.")


def known_benchmark(name: str | None) -> Benchmark | None:
    """The registry entry of a data file's benchmark; None for none, or one this process does not
    know (data of an env from the user's own package: nothing a file names is imported)."""
    if name is None:
        return None
    try:
        return get_benchmark(name)
    except LookupError:
        return None


def world_model_options(
    name: str, data: Transitions, options: Mapping[str, Any], *, progress: bool | None
) -> dict[str, Any]:
    """Arguments for the world model ``name``: ``options`` (None values dropped), the reward
    source (learned where gprl knows no reward function for the data) unless ``options`` sets
    it, and the progress setting, each only where the model class takes it; then whatever the
    class reads off the data itself (``options_from_data(data)``, a classmethod a model may
    define: the true dynamics take the data's benchmark and physics parameters)."""
    benchmark = known_benchmark(data.benchmark)
    reward = "known" if benchmark is not None and benchmark.reward == "known" else "learned"
    wanted = {"reward": reward, "progress": progress, **{k: v for k, v in options.items() if v is not None}}
    cls = model_class(name)
    accepted = inspect.signature(cls).parameters
    chosen = {key: value for key, value in wanted.items() if key in accepted}
    from_data = getattr(cls, "options_from_data", None)
    return {**(from_data(data) if callable(from_data) else {}), **chosen}
