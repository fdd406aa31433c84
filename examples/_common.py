"""What every example script shares: its command line, its result files, its summary and plot.

An example is a frozen config dataclass (a :class:`FrontsConfig` with its benchmark's
defaults), its ``--quick`` values and a ``main``. This module turns the dataclass into a
command line (every field is a ``--kebab-case`` flag, ``--quick`` swaps in tiny values for
CI), runs each seed (:func:`run_fronts_seed`: collect, fit, search, evaluate), and writes
everything into one directory::

    config.json            dataclasses.asdict(config), to rerun or compare runs
    seed_<s>/front.json    the Pareto front found with seed s (gprl-front/1, gprl.load_front)
    seed_<s>/history.csv   one row per generation
    seed_<s>/front_real.csv  the front on the real dynamics from fresh start states
    seed_<s>/model_errors.csv  the world model's one-step errors on held-out episodes
    summary.csv            per complexity: medians over seeds, as the paper reports them
    fronts.png             complexity vs. model and real return, one line per seed + median

Every file is written to a temporary name and renamed, so an interrupted run never leaves a
half-written file behind.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import inspect
import logging
import time
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

import pandas as pd

import gprl
from gprl.atomic import write_atomically, write_json_atomically
from gprl.settings import ExperimentSettings, experiment_settings

logger = logging.getLogger(__name__)

Config = TypeVar("Config")
RunSeed = Callable[[Any, int, Path], pd.DataFrame]
StartStates = Literal["initial", "data"]


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True, kw_only=True)
class FrontsConfig:
    """Pareto fronts of policy equations on a world model and on the real dynamics.

    Each example subclasses this with its benchmark's defaults for the fields that have none
    here; the field order (of ``--help`` and ``config.json``) is this one.

    Attributes:
        env_id: the gymnasium id of the benchmark.
        n_transitions: random-action batch transitions per seed; none for the paper's protocol size.
        hidden_sizes: hidden layers of each per-variable world-model MLP, by default
            MLPWorldModel's (the paper's 3 x 10).
        max_epochs: world-model training epochs; none for MLPWorldModel's default.
        population_size: GP individuals per generation.
        n_generations: generations after the initial population.
        n_start_states: model rollouts scoring each policy (the paper's 1000).
        start_states: where the model rollouts start: initial (the benchmark's start
            distribution) or data (states drawn from the batch).
        horizon: steps per rollout, T.
        seeds: one independent run per seed: data, world model and search.
        n_eval_start_states: real-dynamics episodes scoring each front entry.
        eval_start_states: where the real episodes start: initial or data.
        eval_seed_offset: added to the run's seed for the evaluation start states, so they
            are never the ones the search was scored on.
    """

    env_id: str
    n_transitions: int | None = None
    hidden_sizes: tuple[int, ...] = inspect.signature(gprl.MLPWorldModel).parameters["hidden_sizes"].default
    max_epochs: int | None = None
    population_size: int
    n_generations: int
    n_start_states: int = 1000
    start_states: StartStates
    horizon: int
    seeds: tuple[int, ...] = tuple(range(10))
    n_eval_start_states: int = 1000
    eval_start_states: StartStates
    eval_seed_offset: int = 1_000_003


def quick_sizes(env_id: str) -> dict[str, Any]:
    """The ``--quick`` values: the benchmark's "smoke" row of :mod:`gprl.settings` (seconds, for CI)."""
    smoke = experiment_settings(env_id, "smoke")
    fields = {field.name for field in dataclasses.fields(FrontsConfig)}
    return {name: value for name, value in smoke.to_dict().items() if name in fields} | {
        "hidden_sizes": smoke.hidden_sizes, "seeds": (0,)}


def paper_defaults(env_id: str) -> ExperimentSettings:
    """The benchmark's "paper" row of :mod:`gprl.settings`: an example's defaults."""
    return experiment_settings(env_id, "paper")


SUMMARY_COLUMNS = (
    "complexity",
    "n_seeds",
    "median_model_return",
    "median_real_return",
    "min_real_return",
    "max_real_return",
    "median_success_rate",
)


# ----------------------------------------------------------------------------- command line
def parse_config(
    config_class: type[Config],
    argv: Sequence[str] | None,
    *,
    quick: Mapping[str, Any],
    default_out: str | Path,
) -> tuple[Config, Path]:
    """Build the config from the command line: defaults, then ``--quick`` values, then flags.

    Flags given explicitly always win, so ``--quick --seeds 3`` is a quick run with seed 3.

    Returns:
        The config and the output directory (``--out``).
    """
    parser = _build_parser(config_class, default_out)
    namespace, unknown = parser.parse_known_args(argv)
    if unknown:
        fields = dataclasses.fields(config_class)
        flags = ["--out", "--quick", "--help", *(_flag(field.name) for field in fields)]
        parser.error(_unknown_message(unknown, flags))
    # argparse collects nargs="+" values in lists; config fields hold tuples.
    given = {
        name: tuple(value) if isinstance(value, list) else value
        for name, value in vars(namespace).items()
    }
    out = Path(given.pop("out"))
    use_quick = given.pop("quick")
    config = config_class()
    if use_quick:
        config = dataclasses.replace(config, **quick)
    config = dataclasses.replace(config, **given)
    if not getattr(config, "seeds", (0,)):
        parser.error("--seeds needs at least one seed, e.g. --seeds 0 1 2.")
    return config, out


def _build_parser(config_class: type, default_out: str | Path) -> argparse.ArgumentParser:
    summary, _ = _docstring_parts(config_class.__doc__ or "")
    help_texts: dict[str, str] = {}
    for klass in reversed(config_class.__mro__):  # a subclass's entry replaces its base's
        help_texts.update(_docstring_parts(klass.__doc__ or "")[1])
    parser = argparse.ArgumentParser(
        description=summary,
        allow_abbrev=False,  # a prefix that happens to match today may not tomorrow
    )
    parser.add_argument(
        "--out", default=str(default_out), help=f"directory for all result files (default: {default_out})"
    )
    parser.add_argument(
        "--quick", action="store_true", help="tiny sizes for a smoke test (seconds, not hours)"
    )
    hints = typing.get_type_hints(config_class)
    defaults = config_class()
    for field in dataclasses.fields(config_class):
        options = _argument_options(field.name, hints[field.name])
        # SUPPRESS keeps flags that were not given out of the namespace, so they cannot
        # overwrite the --quick values with the full-size defaults.
        parser.add_argument(
            _flag(field.name),
            dest=field.name,
            default=argparse.SUPPRESS,
            help=f"{help_texts.get(field.name, field.name)} "
            f"(default: {getattr(defaults, field.name)!r})",
            **options,
        )
    return parser


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _argument_options(name: str, annotation: Any) -> dict[str, Any]:
    """argparse options for one field type: scalars, ``Literal``, ``X | None``, ``tuple[X, ...]``."""
    origin, arguments = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin is typing.Literal:
        return {"choices": arguments, "type": type(arguments[0])}
    if annotation in (int, float, str):
        return {"type": annotation, "metavar": annotation.__name__.upper()}
    if origin in (typing.Union, types.UnionType) and type(None) in arguments:
        (inner,) = [argument for argument in arguments if argument is not type(None)]
        return {"type": _optional(inner), "metavar": f"{inner.__name__.upper()}|none"}
    if origin is tuple and len(arguments) == 2 and arguments[1] is Ellipsis:
        inner = arguments[0]
        return {"type": inner, "nargs": "+", "metavar": inner.__name__.upper()}
    raise TypeError(
        f"config field {name!r} has type {annotation!r}; the example command line supports "
        "int, float, str, bool, Literal[...], X | None and tuple[X, ...]."
    )


def _optional(inner: type) -> Callable[[str], Any]:
    def convert(text: str) -> Any:
        return None if text.lower() == "none" else inner(text)

    convert.__name__ = inner.__name__  # argparse names the type in its error messages
    return convert


def _unknown_message(unknown: Sequence[str], known: Sequence[str]) -> str:
    message = f"unrecognized arguments: {' '.join(unknown)}"
    for argument in unknown:
        if argument.startswith("--"):
            close = difflib.get_close_matches(argument.split("=")[0], known, n=1)
            if close:
                message += f"; did you mean {close[0]}?"
    return message + " (see --help for the flags)"


def _docstring_parts(docstring: str) -> tuple[str, dict[str, str]]:
    """The first line and the ``Attributes:`` entries of a Google-style docstring."""
    lines = docstring.strip().splitlines()
    summary = lines[0] if lines else ""
    help_texts: dict[str, str] = {}
    current: str | None = None
    in_attributes = False
    for line in lines[1:]:
        stripped = line.strip()
        if stripped == "Attributes:":
            in_attributes = True
        elif in_attributes and stripped:
            name, colon, text = stripped.partition(":")
            if colon and name.isidentifier():
                current = name
                help_texts[name] = text.strip()
            elif current is not None:  # a continuation line of the current entry
                help_texts[current] += " " + stripped
    return summary, help_texts


# ----------------------------------------------------------------------------- running
def run_fronts_seed(config: FrontsConfig, seed: int, directory: Path) -> pd.DataFrame:
    """One independent run: data, world model, policy search, real-dynamics evaluation."""
    # 1. Batch data from random actions; the search never sees the real system again.
    data = gprl.collect_transitions(config.env_id, config.n_transitions, seed=seed)

    # 2. The world model: one small MLP per state variable, predicting its change.
    model_options = {} if config.max_epochs is None else {"max_epochs": config.max_epochs}
    model = gprl.MLPWorldModel(hidden_sizes=config.hidden_sizes, seed=seed, **model_options).fit(data)
    write_csv(directory / "model_errors.csv", model.generalisation_errors_)

    # 3. Genetic programming on the model; the hall of fame keeps the best per complexity.
    search = gprl.GPRL(
        population_size=config.population_size,
        n_generations=config.n_generations,
        n_start_states=config.n_start_states,
        start_states=config.start_states,
        horizon=config.horizon,
        seed=seed,
    ).fit(model, data)
    search.pareto_front_.save(directory / "front.json")
    write_csv(directory / "history.csv", search.history_)

    # 4. What the user trusts: every front entry on the real dynamics, from fresh starts.
    front_real = gprl.evaluate(
        search.pareto_front_,
        config.env_id,
        n_start_states=config.n_eval_start_states,
        start_states=config.eval_start_states,
        transitions=data,
        horizon=config.horizon,
        seed=seed + config.eval_seed_offset,
    )
    write_csv(directory / "front_real.csv", front_real)
    return front_real


def run_experiment(
    config: Any, out: Path, run_seed: RunSeed = run_fronts_seed, *, title: str
) -> pd.DataFrame:
    """Run ``run_seed(config, seed, directory)`` for every seed, then summarise and plot.

    ``run_seed`` (by default :func:`run_fronts_seed`) writes its per-seed files and returns
    the front scored on the real dynamics (the ``gprl.evaluate`` table). Returns the summary
    table (also printed).
    """
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomically(out / "config.json", dataclasses.asdict(config))
    fronts: dict[int, pd.DataFrame] = {}
    for seed in config.seeds:
        started = time.perf_counter()
        directory = out / f"seed_{seed}"
        directory.mkdir(parents=True, exist_ok=True)
        fronts[seed] = run_seed(config, seed, directory)
        logger.info("seed %d done in %.1f s", seed, time.perf_counter() - started)
    summary = summarise_fronts(fronts)
    write_csv(out / "summary.csv", summary)
    plot_fronts(fronts, summary, out / "fronts.png", title=title)
    print(summary_text(fronts, summary, title=title, out=out))
    return summary


def summarise_fronts(fronts: Mapping[int, pd.DataFrame]) -> pd.DataFrame:
    """Medians over seeds of the policy each front offers at each complexity.

    Fronts of different seeds have entries at different complexities. At complexity c a
    seed offers its best policy (by *model* return, all a user can know without the real
    system) of complexity at most c, that is its last front entry up to c; seeds whose front
    starts above c have nothing to offer and are left out of that row (``n_seeds``).
    """
    rows = []
    levels = sorted({float(level) for frame in fronts.values() for level in frame["complexity"]})
    for seed, frame in fronts.items():
        frame = frame.sort_values("complexity", kind="stable")
        for level in levels:
            simpler = frame[frame["complexity"] <= level]
            if len(simpler):
                entry = simpler.iloc[-1]
                rows.append({
                    "seed": seed,
                    "complexity": level,
                    "model_return": float(entry["model_return"]),
                    "real_return": float(entry["real_return"]),
                    "success_rate": float(entry["success_rate"]),
                })
    if not rows:
        return pd.DataFrame(columns=list(SUMMARY_COLUMNS))
    offered = pd.DataFrame(rows).groupby("complexity")
    summary = offered.agg(
        n_seeds=("seed", "size"),
        median_model_return=("model_return", "median"),
        median_real_return=("real_return", "median"),
        min_real_return=("real_return", "min"),
        max_real_return=("real_return", "max"),
        median_success_rate=("success_rate", "median"),
    ).reset_index()
    return summary[list(SUMMARY_COLUMNS)]


def _number(value: float) -> str:
    return f"{value:.4g}"


def summary_text(
    fronts: Mapping[int, pd.DataFrame], summary: pd.DataFrame, *, title: str, out: Path
) -> str:
    """The summary table and each seed's best real-dynamics policy, for the terminal."""
    best = []
    for seed, frame in fronts.items():
        entry = frame.loc[frame["real_return"].idxmax()]
        best.append({
            "seed": seed,
            "complexity": entry["complexity"],
            "model_return": entry["model_return"],
            "real_return": entry["real_return"],
            "success_rate": entry["success_rate"],
            "expression": entry["expression"],
        })
    return "\n".join([
        f"{title}: {len(fronts)} seed(s). Per complexity, the median over seeds of the best "
        "policy (by model return) up to that complexity:",
        summary.to_string(index=False, float_format=_number),
        "",
        "Best policy on the real dynamics, per seed:",
        pd.DataFrame(best).to_string(index=False, float_format=_number),
        "",
        f"Results in {out}",
    ])


def plot_fronts(
    fronts: Mapping[int, pd.DataFrame], summary: pd.DataFrame, path: Path, *, title: str
) -> Path:
    """Complexity vs. model and real return: one thin line per seed, the median in black."""
    try:
        # The object-oriented API renders PNGs with the Agg canvas and leaves pyplot's
        # global backend alone, so this works on headless machines and inside tests.
        from matplotlib.figure import Figure
    except ImportError as error:  # pragma: no cover - matplotlib is a dependency of gprl
        raise ImportError('plotting the fronts needs matplotlib: pip install "matplotlib"') from error

    figure = Figure(figsize=(10, 4), layout="constrained")
    axes = figure.subplots(1, 2, sharex=True)
    for axis, column, label in [
        (axes[0], "model_return", "return on the world model"),
        (axes[1], "real_return", "return on the real dynamics"),
    ]:
        for seed, frame in fronts.items():
            frame = frame.sort_values("complexity")
            axis.step(frame["complexity"], frame[column], where="post", alpha=0.5, linewidth=1,
                      marker=".", label=f"seed {seed}")
        axis.step(summary["complexity"], summary[f"median_{column}"], where="post",
                  color="black", linewidth=2.5, marker="o", label="median")
        axis.set_xlabel("complexity")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    if len(fronts) <= 10:
        axes[1].legend(fontsize="small")
    figure.suptitle(title)
    write_atomically(path, lambda temporary: figure.savefig(temporary, format="png", dpi=120))
    return path


# ----------------------------------------------------------------------------- files
def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    """Write ``frame`` as CSV without its index, atomically."""
    return write_atomically(path, lambda temporary: frame.to_csv(temporary, index=False))


