"""``gprl reproduce``: the paper's experiments, baselines, tables and figures from one command.

Per benchmark, as the paper (§4): one data set and one world model (``OUT/<benchmark>/shared``;
the model's seed is 0, separate from the search seeds), ``--runs`` GPRL searches on it
(``OUT/<benchmark>/run-seed<s>``, each a ``gprl run`` directory), and both baselines trained
on the same model with the same fitness (``OUT/<benchmark>/baselines``: the NN policy, then
symbolic regression imitating it). Then the report (:mod:`gprl.cli.report`): CSV tables,
the paper's figures as PNG and ``OUT/REPORT.md``.

Idempotent and resumable: a finished step is skipped (its result files exist), a killed run
resumes from its checkpoint, and the report is rebuilt from whatever runs exist. Runs go
to ``--workers`` local processes, each limited to its share of the cores -- on two cores,
oversubscribed thread pools made 3-4 searches side by side 10-20 times slower, not 2 -- or,
with ``--backend ray``, to Ray tasks with one core each.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from gprl.atomic import write_json_atomically
from gprl.cli.run_directory import run_finished
from gprl.threads import THREAD_VARIABLES

logger = logging.getLogger(__name__)

DEFAULT_BENCHMARKS = ("mountain-car", "cart-pole", "industrial-benchmark")


def reproduce(benchmarks: Sequence[str] = DEFAULT_BENCHMARKS, *, scale: str = "quick", n_runs: int = 10,
              workers: int = 1, out: str | Path = "results", vary_model: bool = False,
              progress: bool | None = None, backend: Any = None) -> Path:
    """Run (or resume) every experiment of ``benchmarks`` into ``out``; returns ``out/REPORT.md``.

    ``vary_model`` adds ``n_runs`` runs that each collect their own data and fit their own
    model with the run's seed (``own-model-seed<s>``), reported separately: how much of the
    spread between runs is the model's rather than the search's.

    ``backend`` (a :class:`~gprl.distributed.ray_backend.RayBackend`) runs the GPRL runs as
    Ray tasks instead of ``workers`` local processes, the shared data set and model put in
    Ray's object store once; each task writes its run directory under ``out``, which must
    therefore be on a file system every node sees (on one machine it is).
    """
    from gprl.cli.report import write_report
    from gprl.envs.registry import get_benchmark
    from gprl.settings import SCALES

    if scale not in SCALES:
        raise ValueError(f"--scale must be one of {', '.join(SCALES)}, got {scale!r}.")
    for name, value in (("--runs", n_runs), ("--workers", workers)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}.")
    entries = [get_benchmark(name) for name in benchmarks]  # an unknown name fails before any work
    out = Path(out)
    for benchmark in entries:
        started = time.perf_counter()
        directory = out / benchmark.slug
        settings = _settings(benchmark.id, scale)
        try:
            shared = prepare_shared(settings, directory / "shared", progress=progress)
            seeds = list(range(n_runs))
            todo = [seed for seed in seeds if not run_finished(directory / f"run-seed{seed}")]
            logger.info("%s: %d of %d runs to do", benchmark.id, len(todo), n_runs)
            # every run is scored on the real starts of the shared seed, as the baselines are
            evaluated = settings.replace(eval_seed=settings.evaluation_seed())
            jobs = [(evaluated.replace(seed=seed).to_dict(), str(directory / f"run-seed{seed}"), str(shared))
                    for seed in todo]
            own = [(evaluated.replace(seed=seed).to_dict(), str(directory / f"own-model-seed{seed}"), None)
                   for seed in seeds if vary_model and not run_finished(directory / f"own-model-seed{seed}")]
            baselines = None if (directory / "baselines" / "sr_summary.json").is_file() else \
                (_baselines_one, (settings.to_dict(), str(directory / "baselines"), str(shared)))
            if backend is None:
                _map(schedule([(_run_one, job) for job in jobs + own], baselines, workers), workers)
            else:
                _map_on_backend(backend, jobs, own, shared)
            rescore_on_shared_starts([directory / f"run-seed{seed}" for seed in seeds], evaluated, shared,
                                     progress=progress)
            run_baselines(settings, directory / "baselines", shared, progress=progress)  # a no-op once done
        finally:  # an invocation that failed or was interrupted (Ctrl-C) spent its time on the experiment too
            if directory.is_dir():
                _add_seconds(directory / "timing.json", scale, time.perf_counter() - started)
    return write_report(out, [benchmark.slug for benchmark in entries])


def _settings(benchmark_id: str, scale: str) -> Any:
    from gprl.settings import experiment_settings

    return experiment_settings(benchmark_id, scale, seed=0)


def prepare_shared(settings: Any, shared: Path, *, progress: bool | None) -> Path:
    """The one data set and world model of a benchmark's experiments (made once, atomically).

    A committed model without its data (the Industrial Benchmark's 100,000 transitions are too
    large to commit) gets the data collected again with the same seed; the runs' stored
    digests then check that they are the data the model was fitted on. Data are collected
    with portable numerics (:mod:`gprl.data.portable`), so that a clone on another CPU
    collects the same bits.
    """
    from gprl.cli.run import world_model_options
    from gprl.data import Transitions
    from gprl.data.portable import collect_portably
    from gprl.models import make

    if (shared / "model").is_dir() and (shared / "data.parquet").is_file():
        return shared
    if (shared / "model").is_dir() and (shared / "config.json").is_file():
        logger.info("%s: collecting the shared data again (seed %d)", settings.benchmark, settings.seed)
        collect_portably(settings.benchmark, settings.n_transitions, seed=settings.seed,
                         path=shared / "data.parquet", progress=progress)
        return shared
    staging = shared.with_name(shared.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    collect_portably(settings.benchmark, settings.n_transitions, seed=settings.seed,
                     path=staging / "data.parquet", progress=progress)
    data = Transitions.load(staging / "data.parquet")
    options = world_model_options(settings.world_model, data, settings.model_options(), progress=progress)
    make(settings.world_model, **options).fit(data).save(staging / "model")
    write_json_atomically(staging / "config.json", settings.to_dict())
    staging.rename(shared)
    return shared


def run_baselines(settings: Any, directory: Path, shared: Path, *, progress: bool | None) -> None:
    """The NN policy and the SR baseline, in a run-like directory on the shared data and model."""
    from gprl.cli.baseline import run_nn_baseline, run_sr_baseline
    from gprl.settings import sr_settings

    directory.mkdir(parents=True, exist_ok=True)
    write_json_atomically(directory / "config.json", settings.to_dict())
    for name in ("data.parquet", "model"):
        target = directory / name
        if not target.exists():
            (shutil.copytree if (shared / name).is_dir() else shutil.copy2)(shared / name, target)
    sizes = sr_settings(settings.benchmark, settings.scale)
    if not (directory / "nn_policy.json").is_file():
        print(run_nn_baseline(directory, n_generations=sizes["nn_generations"], progress=progress).summary())
    if not (directory / "sr_summary.json").is_file():
        print(run_sr_baseline(directory, progress=progress).summary())


def _baselines_one(job: tuple[dict[str, Any], str, str]) -> str:
    """:func:`run_baselines` in a worker process (the settings as a dict)."""
    from gprl.settings import ExperimentSettings

    values, directory, shared = job
    run_baselines(ExperimentSettings.from_dict(values), Path(directory), Path(shared), progress=False)
    return directory


def schedule(runs: list[tuple[Any, Any]], baselines: tuple[Any, Any] | None,
             workers: int) -> list[tuple[Any, Any]]:
    """The order in which ``workers`` processes take the GPRL runs and the baselines (NN, then
    SR; None once they are done).

    With one worker the baselines come last, as before. With more they come second, so that
    they run beside the first runs: they take about as long as a run (Table 2's SR population
    of 10,000 on CPB and the IB longer), and queued last they would run alone while the
    other workers sit idle once the runs are done.
    """
    if baselines is None:
        return list(runs)
    if workers == 1 or not runs:
        return [*runs, baselines]
    return [runs[0], baselines, *runs[1:]]


def rescore_on_shared_starts(runs: Sequence[Path], settings: Any, shared: Path, *, progress: bool | None) -> list[Path]:
    """Score again, on the real start states of ``settings.evaluation_seed()``, the finished runs
    that were scored on others (made before every run got the shared seed's); the search and
    its front are kept. Returns the runs scored again."""
    from gprl.cli.run import write_real_tables
    from gprl.cli.run_directory import RunLock
    from gprl.data import Transitions
    from gprl.envs.registry import get_benchmark
    from gprl.front import load_front
    from gprl.settings import ExperimentSettings

    rescored = []
    for run in runs:
        config = run / "config.json"
        if not run_finished(run) or not config.is_file():
            continue
        saved = ExperimentSettings.read(config)
        if saved.evaluation_seed() == settings.evaluation_seed():
            continue
        logger.info("%s: scoring the front again on the shared real start states", run)
        moved = saved.replace(eval_seed=settings.evaluation_seed())
        with RunLock(run):
            write_real_tables(run, load_front(run / "front.json"), get_benchmark(saved.benchmark), moved,
                              Transitions.load(shared / "data.parquet", benchmark=saved.benchmark), progress=progress)
            write_json_atomically(config, moved.to_dict())
        rescored.append(run)
    return rescored


def _run_one(job: tuple[dict[str, Any], str, str | None]) -> str:
    """One GPRL run on the shared data and model, or on its own (``shared`` None), resumed
    where a checkpoint exists."""
    from gprl.cli.run import run_pipeline
    from gprl.settings import ExperimentSettings

    values, directory, shared = job
    directory_path = Path(directory)
    sources = {} if shared is None else {"data_path": Path(shared) / "data.parquet", "model_path": Path(shared) / "model"}
    run_pipeline(ExperimentSettings.from_dict(values), directory_path, **sources,
                 resume=(directory_path / "config.json").is_file(), progress=False)
    return directory


def _map(tasks: list[tuple[Any, Any]], workers: int) -> None:
    """Each ``(function, job)`` of ``tasks``, in order: in this process for one worker (or one
    task), else in spawned processes with their share of the cores each.

    A task that fails in a worker is reported when it fails, not when the tasks before it
    end (hours later for a paper-scale search); the others go on, and the first failure is
    raised once all have stopped."""
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            logger.info("done: %s", _call(task))
        return
    workers = min(workers, len(tasks))
    threads = max(1, (os.cpu_count() or 1) // workers)
    context = multiprocessing.get_context("spawn")
    others = set(multiprocessing.active_children())
    failures: list[BaseException] = []
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_limit_threads, initargs=(threads,)) as pool:
        try:
            futures = {pool.submit(_call, task): task for task in tasks}  # taken up in this order
            for future in as_completed(futures):
                error = future.exception()
                if error is None:
                    logger.info("done: %s", future.result())
                    continue
                failures.append(error)
                logger.error("%s failed: %s (the other jobs go on; gprl reproduce reports this again when they "
                             "stop)", _task_label(futures[future]), error)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (gprl.cli.errors.Terminated)
            # Leaving the pool would wait for the searches still running to finish, hours
            # later; stopped now, they resume from their last checkpoints.
            _stop(set(multiprocessing.active_children()) - others)
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    if failures:
        raise failures[0]


def _task_label(task: tuple[Any, Any]) -> str:
    """The directory a task writes (its job's second item), else the function's name."""
    function, job = task
    if isinstance(job, tuple) and len(job) > 1 and isinstance(job[1], str):
        return job[1]
    return getattr(function, "__name__", repr(function))


def _stop(workers: set[Any], *, seconds: float = 30.0) -> None:
    """Terminate ``workers`` and wait until they have exited (polled: a ``join`` right after
    the signal was seen to return with the worker still running)."""
    for worker in workers:
        worker.terminate()
    deadline = time.monotonic() + seconds
    while any(worker.is_alive() for worker in workers) and time.monotonic() < deadline:
        time.sleep(0.02)


def _call(task: tuple[Any, Any]) -> Any:
    function, job = task
    return function(job)


def _map_on_backend(backend: Any, jobs: list[Any], own: list[Any], shared: Path) -> None:
    """The runs as tasks of ``backend``: those on the shared data and model get both from its
    object store (put there once), the others collect and fit their own."""
    from gprl.data import Transitions
    from gprl.models import load_model

    if jobs:
        objects = {"data": Transitions.load(shared / "data.parquet"), "model": load_model(shared / "model")}
        for directory in backend.map(_run_one_in_memory, [job[:2] for job in jobs], shared=objects):
            logger.info("done: %s", directory)
    if own:
        for directory in backend.map(_run_one_in_memory, [job[:2] for job in own]):
            logger.info("done: %s", directory)


def _run_one_in_memory(values: dict[str, Any], directory: str, *, data: Any = None, model: Any = None) -> str:
    """:func:`_run_one` with the shared data and model as objects (a backend task)."""
    from gprl.cli.run import run_pipeline
    from gprl.settings import ExperimentSettings

    directory_path = Path(directory)
    run_pipeline(ExperimentSettings.from_dict(values), directory_path, data=data, model=model,
                 resume=(directory_path / "config.json").is_file(), progress=False)
    return directory


def _limit_threads(threads: int) -> None:
    """In a fresh worker, before torch or numba load: every thread pool gets ``threads``."""
    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)


def _add_seconds(path: Path, scale: str, seconds: float) -> None:
    """Wall time spent on a benchmark's experiment, summed over the invocations that worked on it."""
    record = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    record[scale] = record.get(scale, 0.0) + seconds
    write_json_atomically(path, record)
