"""Handlers behind the ``gprl`` sub-commands (argument parsing lives in :mod:`gprl.cli.main`)."""

from __future__ import annotations

import argparse
import inspect
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

import gprl
from gprl.cli.main import given
from gprl.envs.registry import get_benchmark


def collect(arguments: argparse.Namespace) -> int:
    """``gprl collect BENCHMARK``: generate the paper's batch data (or random-action episodes) and save it."""
    benchmark = get_benchmark(arguments.benchmark, allow_import=True)
    started = time.perf_counter()
    names = {key: value for key in ("state_names", "action_names") if (value := getattr(arguments, key)) is not None}
    data = gprl.collect_transitions(
        arguments.benchmark,
        arguments.n_transitions,
        seed=arguments.seed,
        episode_length=arguments.episode_length,
        progress=_progress(arguments),
        **names,
    )
    out = arguments.out or Path(f"{benchmark.slug}.parquet")
    path = data.save(out)
    terminal_share = float(np.mean(data.terminals))
    print(
        f"collected {len(data):,} transitions in {data.n_episodes} episodes of {benchmark.id} "
        f"in {time.perf_counter() - started:.1f} s -> {path}\n"
        f"  states: {', '.join(data.state_names)}; actions: {', '.join(data.action_names)}; "
        f"share of absorbing successor states: {terminal_share:.1%}"
    )
    return 0


def fit(arguments: argparse.Namespace) -> int:
    """``gprl fit DATA``: train a world model, save it and print its generalisation errors."""
    from gprl.cli.data_options import load_options, typed_benchmark
    from gprl.cli.reports import model_report
    from gprl.cli.run import check_finite_predictions, known_benchmark, world_model_options
    from gprl.models import make, model_class

    benchmark_id = typed_benchmark(arguments.benchmark)
    data = gprl.Transitions.load(arguments.data, **load_options(arguments), benchmark=benchmark_id)
    benchmark = known_benchmark(data.benchmark)
    if data.benchmark is not None and benchmark is None:
        print(f"note: {data.benchmark!r} is not registered in this process; reward and terminal are learned from the data.")
    name = arguments.world_model or (benchmark.world_model if benchmark else "mlp")
    accepted = inspect.signature(model_class(name)).parameters
    for flag, key in (("--reward", "reward"), ("--max-epochs", "max_epochs")):
        if getattr(arguments, key) is not None and key not in accepted:
            raise ValueError(f"the {name} world model has no {key} setting; drop {flag}.")
    given_options = {"seed": arguments.seed, "reward": arguments.reward, "max_epochs": arguments.max_epochs}
    options = world_model_options(name, data, given_options, progress=_progress(arguments))
    model = make(name, **options)
    started = time.perf_counter()
    model.fit(data)
    seconds = time.perf_counter() - started
    check_finite_predictions(model, data)
    out = arguments.out or arguments.data.with_name(arguments.data.stem + "-model")
    model.save(out)
    print(f"fitted {name} world model on {len(data):,} transitions in {seconds:.1f} s -> {out}")
    print(model_report(model, data, seed=arguments.seed, **given(arguments, "rollout_steps", "agreement_starts")))
    return 0


def run(arguments: argparse.Namespace) -> int:
    """``gprl run BENCHMARK``: the whole pipeline into a run directory."""
    from gprl.cli.data_options import check_data_options_apply, load_options
    from gprl.cli.run import run_pipeline
    from gprl.settings import experiment_settings

    check_data_options_apply(arguments)
    benchmark = get_benchmark(arguments.benchmark, allow_import=True)
    settings = experiment_settings(benchmark, arguments.scale, seed=arguments.seed)
    overrides = {
        name: getattr(arguments, name)
        for name in ("world_model", "population_size", "n_generations", "n_start_states", "start_states",
                     "horizon", "gamma", "quality", "local_search", "n_mutation_copies", "normalize_inputs",
                     "constant_probability", "n_eval_start_states", "eval_seed", "max_seconds")
        if getattr(arguments, name) is not None
    }
    settings = settings.replace(**overrides)
    if arguments.show_config:
        print(json.dumps(settings.to_dict(), indent=2))
        return 0
    out = arguments.out or Path("runs") / f"{benchmark.slug}-{arguments.scale}-seed{arguments.seed}"
    backend = _backend(arguments)
    try:
        result = run_pipeline(settings, out, data_path=arguments.data, model_path=arguments.model,
                              resume=arguments.resume, progress=_progress(arguments), backend=backend,
                              data_options=load_options(arguments))
    finally:
        if backend is not None:
            backend.close()
    print(result.summary())
    return 0


def evaluate(arguments: argparse.Namespace) -> int:
    """``gprl evaluate FRONT``: score every entry of a front file on the real task."""
    from gprl.cli.data_options import check_data_options_apply, load_options

    check_data_options_apply(arguments)
    if arguments.front.is_dir():
        return _evaluate_run_directory(arguments)
    front = gprl.load_front(arguments.front)
    if arguments.out is not None and arguments.out.resolve() == arguments.front.resolve():
        raise ValueError(f"-o {arguments.out} is the front itself; write the scores to another file.")
    env = arguments.env
    if env is None:
        if front.benchmark is None:
            raise ValueError(f"{arguments.front} names no benchmark; pass --env with the task to score on.")
        env = get_benchmark(front.benchmark)  # a name from a file: resolved, never imported
    else:
        env = get_benchmark(env, allow_import=True)
    # The start states must be the task's: the data are read as its data (names checked, in its order).
    transitions = (gprl.Transitions.load(arguments.data, **load_options(arguments), benchmark=env.id)
                   if arguments.data else None)
    gamma = arguments.gamma
    if gamma is None and env.kind == "gymnasium":  # gprl cannot know its discount: the search's
        gamma = front.fitness_info.get("gamma")
    scores = gprl.evaluate(
        front,
        env,
        **given(arguments, "n_start_states", "start_states", "seed"),
        transitions=transitions,
        horizon=arguments.horizon,
        gamma=gamma,
        progress=_progress(arguments),
    )
    with pd.option_context("display.max_colwidth", 80, "display.width", 160):
        print(scores.to_string(index=False))
    if arguments.out:
        scores.to_csv(arguments.out, index=False)
    if env.kind != "gymnasium":
        from gprl.cli.references import reference_lines, reference_policies

        references = [
            gprl.evaluate(policy, env, **given(arguments, "n_start_states", "start_states", "seed"),
                          transitions=transitions, horizon=arguments.horizon, gamma=gamma, progress=False)
            .assign(policy=name) for name, policy in reference_policies(front, env).items()
        ]
        table = pd.concat(references, ignore_index=True)
        table["start_states"] = arguments.start_states or ("data" if env.kind == "industrial" else "initial")
        print("For reference, real returns on the same start states:")
        print("\n".join(reference_lines(table, env)))
    return 0


def bench(arguments: argparse.Namespace) -> int:
    """``gprl bench``: JSON lines with generation time, model throughput and cache hit rate."""
    from gprl.cli.bench import run_benchmarks

    options = {"n_generations": arguments.generations} if arguments.generations is not None else {}
    for record in run_benchmarks(quick=arguments.quick, seed=arguments.seed, only=arguments.only, **options):
        print(json.dumps(record), flush=True)
    return 0


def baseline(arguments: argparse.Namespace) -> int:
    """``gprl baseline nn-policy|sr RUN``: a paper baseline on the run's model, saved beside its front."""
    from gprl.cli.baseline import run_nn_baseline, run_sr_baseline

    options = {key: value for key, value in (("n_generations", arguments.generations),
                                             ("population_size", arguments.population_size),
                                             ("seed", arguments.seed)) if value is not None}
    if arguments.name == "sr":
        if arguments.samples is not None:
            options["n_samples"] = arguments.samples
        print(run_sr_baseline(arguments.run, progress=_progress(arguments), **options).summary())
        return 0
    if arguments.samples is not None:
        raise ValueError("--samples is the size of D̂ for the sr baseline; nn-policy trains on the run's start states.")
    print(run_nn_baseline(arguments.run, progress=_progress(arguments), **options).summary())
    return 0


def reproduce(arguments: argparse.Namespace) -> int:
    """``gprl reproduce [BENCHMARK ...]``: runs, baselines, tables, figures and REPORT.md."""
    from gprl.cli.reproduce import DEFAULT_BENCHMARKS
    from gprl.cli.reproduce import reproduce as run_experiments

    if arguments.report_only:
        from gprl.cli.report import write_report
        from gprl.envs.registry import get_benchmark

        slugs = [get_benchmark(name).slug for name in arguments.benchmarks or ()]
        print(f"report: {write_report(arguments.out, slugs)}")
        return 0
    backend = _backend(arguments)
    try:
        report = run_experiments(arguments.benchmarks or DEFAULT_BENCHMARKS, scale=arguments.scale,
                                 n_runs=arguments.runs, workers=arguments.workers, out=arguments.out,
                                 vary_model=arguments.vary_model, progress=_progress(arguments), backend=backend)
    finally:
        if backend is not None:
            backend.close()
    print(f"report: {report}")
    return 0


def export(arguments: argparse.Namespace) -> int:
    """``gprl export FRONT --entry C --to python|c|st``: one front entry as code for its controller."""
    from gprl.export import export_policy

    front = gprl.load_front(arguments.front)
    entry = front.best() if arguments.entry is None else _entry(front, arguments.entry, arguments.front)
    header = (f"Exported by gprl {gprl.__version__} from {arguments.front.name}: complexity {entry.complexity:g}, "
              f"model return {entry.model_return:.6g}" + (f", {front.benchmark}" if front.benchmark else "") + ".")
    source = export_policy(entry.policy, arguments.to, name=arguments.name, header=header)
    if arguments.out is None:
        print(source, end="")
        return 0
    if arguments.out.resolve() == arguments.front.resolve():
        raise ValueError(f"--out {arguments.out} is the front itself; choose another file.")
    from gprl.atomic import write_text_atomically

    path = write_text_atomically(arguments.out, source)
    print(f"complexity {entry.complexity:g} ({entry.display_expression()}) as {arguments.to} -> {path}")
    return 0


def _entry(front: gprl.ParetoFront, complexity: float, path: Path) -> gprl.FrontEntry:
    try:
        return front[complexity]
    except KeyError:
        raise LookupError(f"{path} has no entry of complexity {complexity:g}; its complexities are "
                          f"{', '.join(f'{c:g}' for c in front.complexities)}.") from None


def _backend(arguments: argparse.Namespace) -> object:
    """``--backend``/``--address`` as a backend object (None: this process)."""
    from gprl.distributed import resolve_backend

    return resolve_backend(arguments.backend, address=arguments.address)


RUN_DIRECTORY_FIXES = ("env", "n_start_states", "start_states", "data", "horizon", "gamma", "seed")


def _evaluate_run_directory(arguments: argparse.Namespace) -> int:
    """``gprl evaluate RUN_DIR``: the run's front now (its checkpoint's while unfinished),
    scored as ``gprl run`` scores it (:mod:`gprl.cli.unfinished`)."""
    from gprl.cli.references import reference_lines
    from gprl.cli.unfinished import baseline_lines, run_front, score_run_front

    directory = arguments.front
    fixed = [name for name in RUN_DIRECTORY_FIXES if getattr(arguments, name) is not None]
    if fixed:
        flags = ", ".join("--" + name.replace("_", "-") for name in fixed)
        raise ValueError(f"{flags}: a run directory is scored on its own task, data and evaluation start states "
                         f"(its config.json); to score on others, pass its front.json instead of {directory}.")
    if arguments.out is not None and arguments.out.resolve().is_relative_to(directory.resolve()):
        raise ValueError(f"-o {arguments.out} is inside the run directory, which this never writes; choose another path.")
    current = run_front(directory)
    scores, references = score_run_front(current, progress=_progress(arguments))
    print(current.heading(directory))
    print(scores.to_string(index=False, float_format=lambda value: f"{value:.4g}"))
    print("For reference, real returns on the same start states:")
    print("\n".join([*reference_lines(references, get_benchmark(current.settings.benchmark)),
                     *baseline_lines(directory, current.settings)]))
    if arguments.out:
        scores.to_csv(arguments.out, index=False)
    return 0


def _progress(arguments: argparse.Namespace) -> bool | None:
    """``--no-progress`` silences the bars; otherwise they show when a person watches."""
    return False if arguments.no_progress else None
