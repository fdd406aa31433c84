"""The ``gprl`` command line: ``collect``, ``fit``, ``run``, ``evaluate``, ``bench``, ``baseline``, ``reproduce``, ``export``.

Every sub-command is a thin layer over the public Python API (handlers in
:mod:`gprl.cli.commands`); it parses arguments, calls the library and prints a readable
summary. Long work shows a progress bar unless ``--no-progress`` is given.
"""

from __future__ import annotations

import argparse
import functools
import logging
import warnings
from collections.abc import Sequence
from pathlib import Path

logger = logging.getLogger("gprl")

SCALES = ("smoke", "quick", "paper")  # gprl.settings.SCALES, restated so --help loads nothing
BENCHMARK_HELP = (
    "mountain-car, cart-pole, industrial-benchmark, a gprl id (gprl/CartPole-v0) or any registered "
    "gymnasium id with a Box action space (Pendulum-v1; pkg.module:Env-v0 imports pkg.module)"
)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gprl`` console script; returns the process exit code."""
    parser = build_parser()
    arguments = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if arguments.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    from gprl.cli.errors import report, sigterm_as_interrupt, warning_printer

    try:
        with warnings.catch_warnings(), sigterm_as_interrupt():  # both restored for an in-process caller
            warnings.showwarning = warning_printer(arguments.command, warnings.showwarning)  # one line too
            return int(arguments.handler(arguments) or 0)
    except (Exception, KeyboardInterrupt) as error:  # the one error path: gprl.cli.errors
        return report(arguments.command, error, verbose=arguments.verbose)


def build_parser() -> argparse.ArgumentParser:
    from gprl import __version__
    from gprl.cli import commands as handlers  # handlers import the library only when called

    parser = argparse.ArgumentParser(
        prog="gprl",
        description="Interpretable policy equations by genetic programming on world models.",
    )
    parser.add_argument("--version", action="version", version=f"gprl {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_collect(commands, handlers)
    _add_fit(commands, handlers)
    _add_run(commands, handlers)
    _add_evaluate(commands, handlers)
    _add_bench(commands, handlers)
    _add_baseline(commands, handlers)
    _add_reproduce(commands, handlers)
    _add_export(commands, handlers)
    return parser


def _add_collect(commands: argparse._SubParsersAction, handlers: object) -> None:
    collect = commands.add_parser("collect", help="generate batch transition data for a benchmark")
    collect.add_argument("benchmark", help=BENCHMARK_HELP)
    collect.add_argument("-n", "--n-transitions", type=int, default=None, help="transitions to record (default: the benchmark's protocol size)")
    collect.add_argument("--episode-length", type=int, default=None, help="steps per episode (default: the protocol's)")
    collect.add_argument("--state-names", type=_names, default=None, metavar="A,B,...", help="names of a gymnasium env's observations (default x0, x1, ...)")
    collect.add_argument("--action-names", type=_names, default=None, metavar="A,B,...", help="names of a gymnasium env's actions (default a0, a1, ...)")
    seed = _default("gprl.data.collect:collect_transitions", "seed")
    collect.add_argument("--seed", type=int, default=seed, help=f"seeds the episodes and actions (default: {seed})")
    collect.add_argument("-o", "--out", type=Path, default=None, help="CSV or Parquet file (default: <benchmark>.parquet)")
    _add_progress(collect)
    collect.set_defaults(handler=handlers.collect)


def _add_fit(commands: argparse._SubParsersAction, handlers: object) -> None:
    fit = commands.add_parser("fit", help="train a world model on a data file and report its errors")
    fit.add_argument("data", type=Path, help="transitions file (.csv or .parquet; see docs/own-data.md)")
    fit.add_argument("--world-model", default=None, help="registered world model (default: the benchmark's, mlp for unknown data)")
    fit.add_argument("--reward", choices=("known", "learned"), default=None, help="reward and terminal from the benchmark's function or learned from the data (default: known where gprl has the function)")
    seed = _default("gprl.settings:experiment_settings", "seed")
    fit.add_argument("--seed", type=int, default=seed, help=f"seeds the weights, minibatches and data split (default: {seed})")
    fit.add_argument("--max-epochs", type=int, default=None, help="training epochs (default: the model's)")
    fit.add_argument("-o", "--out", type=Path, default=None, help="model directory (default: <data>-model)")
    fit.add_argument("--rollout-steps", type=int, default=None, help=f"open-loop rollout length for the error report (default: {_default('gprl.cli.reports:model_report', 'rollout_steps')})")
    fit.add_argument("--agreement-starts", type=int, default=None, help=f"IB only: branch points of the policy-ranking check against the real plant, 0 to skip (default: {_default('gprl.cli.reports:model_report', 'agreement_starts')})")
    _add_data_columns(fit, "DATA", benchmark=True)
    _add_progress(fit)
    fit.set_defaults(handler=handlers.fit)


def _add_run(commands: argparse._SubParsersAction, handlers: object) -> None:
    run = commands.add_parser("run", help="collect, fit, search and evaluate: the whole GPRL pipeline")
    run.add_argument("benchmark", help=BENCHMARK_HELP)
    scale = _default("gprl.settings:experiment_settings", "scale")
    run.add_argument("--scale", choices=SCALES, default=scale, help=f"built-in settings: smoke (seconds), quick (minutes) or paper (default: {scale})")
    run.add_argument("--show-config", action="store_true", help="print the resolved settings as JSON and exit")
    seed = _default("gprl.settings:experiment_settings", "seed")
    run.add_argument("--seed", type=int, default=seed, help=f"seeds data, model and search (default: {seed})")
    run.add_argument("--data", type=Path, default=None, help="use this transitions file instead of collecting")
    run.add_argument("--model", type=Path, default=None, help="use this model directory instead of fitting")
    run.add_argument("--out", type=Path, default=None, help="run directory (default: runs/<benchmark>-<scale>-seed<seed>)")
    run.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    run.add_argument("--world-model", default=None, help="registered world model (default: the scale's)")
    run.add_argument("--population-size", type=int, default=None, help="GP individuals per generation")
    run.add_argument("--n-generations", type=int, default=None, help="generations after the initial population")
    run.add_argument("--n-start-states", type=int, default=None, help="model rollouts scoring each policy")
    run.add_argument("--start-states", choices=("initial", "data"), default=None, help="where model rollouts start: the start distribution or data states")
    run.add_argument("--horizon", type=int, default=None, help="rollout length T (default: the benchmark's; needed for envs without max_episode_steps)")
    run.add_argument("--gamma", type=float, default=None, help="discount γ (default: the benchmark's; needed for gymnasium envs)")
    run.add_argument("--quality", type=float, default=None, help="set γ = quality^(1/(T−1)) instead (the paper's formula uses 0.05)")
    run.add_argument("--local-search", choices=("best", "tournament"), default=None, help="whom cancellation and terminal mutation work on: the paper's best (default) or tournament winners")
    run.add_argument("--n-mutation-copies", type=int, default=None, help="copies per terminal mutation (default: N·r_a, the paper's)")
    run.add_argument("--normalize-inputs", default=None, metavar="HOW", help="what policies read: 'data' (training statistics; the default for the IB), 'none', or the benchmark's named constants ('paper' for the IB)")
    run.add_argument("--constant-probability", type=float, default=None, help="chance that a new random leaf is a constant (default: uniform over the terminals)")
    run.add_argument("--n-eval-start-states", type=int, default=None, help="real episodes scoring each front entry")
    run.add_argument("--eval-seed", type=int, default=None,
                     help="seed of the real start states (default: --seed + 1,000,003); give runs of several seeds "
                          "the same one to score them on the same starts")
    run.add_argument("--max-seconds", type=float, default=None, help="stop the search after this many seconds of this invocation (a resumed run gets them afresh; the checkpoint keeps the total)")
    _add_data_columns(run, "--data", benchmark=False)
    _add_backend(run, "each generation's rollouts on Ray actors; the same front as local")
    _add_progress(run)
    run.set_defaults(handler=handlers.run)


def _add_evaluate(commands: argparse._SubParsersAction, handlers: object) -> None:
    evaluate = commands.add_parser("evaluate", help="score a front.json, or a run's front so far, on the real task")
    evaluate.add_argument("front", type=Path, help="a front.json (gprl-front/1), or a run directory: its front "
                          "(its latest checkpoint's while the run goes on) scored as gprl run scores it")
    evaluate.add_argument("--env", default=None, help="the task to score on (default: the front's benchmark; " + BENCHMARK_HELP + ")")
    evaluate.add_argument("--n-start-states", type=int, default=None, help=f"episodes per entry (default: {_default('gprl.evaluation:evaluate', 'n_start_states')})")
    evaluate.add_argument("--start-states", choices=("initial", "data"), default=None, help=f"the start distribution or states from --data (default: {_default('gprl.evaluation:evaluate', 'start_states')})")
    evaluate.add_argument("--data", type=Path, default=None, help="transitions for the 'data' protocol")
    evaluate.add_argument("--horizon", type=int, default=None, help="episode length T (default: the benchmark's)")
    evaluate.add_argument("--gamma", type=float, default=None, help="discount γ (default: the front's, else the benchmark's)")
    evaluate.add_argument("--seed", type=int, default=None, help=f"seeds the start states; differ from the search's (default: {_default('gprl.evaluation:evaluate', 'seed')})")
    evaluate.add_argument("-o", "--out", type=Path, default=None, help="write the scores as CSV (never over the front)")
    _add_data_columns(evaluate, "--data", benchmark=False)
    _add_progress(evaluate)
    evaluate.set_defaults(handler=handlers.evaluate)


def _add_bench(commands: argparse._SubParsersAction, handlers: object) -> None:
    bench = commands.add_parser("bench", help="measure fitness and model speed (JSON lines)")
    bench.add_argument("--quick", action="store_true", help="small sizes, for a smoke test")
    bench.add_argument("--generations", type=int, default=None, help=f"generations timed (default: {_default('gprl.cli.bench:run_benchmarks', 'n_generations')})")
    seed = _default("gprl.cli.bench:run_benchmarks", "seed")
    bench.add_argument("--seed", type=int, default=seed, help=f"seeds data, model and search (default: {seed})")
    bench.add_argument("--only", type=_bench_groups, default=None, metavar="GROUP,...",
                       help="measure only these record groups: model, generation, paper, ib (default: all)")
    bench.set_defaults(handler=handlers.bench)


def _bench_groups(text: str) -> tuple[str, ...]:
    """``--only``'s comma-separated record groups, each one ``gprl bench`` knows."""
    from gprl.cli.bench import GROUPS

    groups = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [group for group in groups if group not in GROUPS]
    if unknown or not groups:
        raise argparse.ArgumentTypeError(f"unknown record group(s) {', '.join(unknown) or '(none given)'}; "
                                         f"choose from {', '.join(GROUPS)}")
    return groups


def _add_reproduce(commands: argparse._SubParsersAction, handlers: object) -> None:
    reproduce = commands.add_parser("reproduce", help="the paper's experiments, baselines, tables and figures (resumable)")
    function = "gprl.cli.reproduce:reproduce"
    reproduce.add_argument("benchmarks", nargs="*", default=None,
                           help="mountain-car, cart-pole, industrial-benchmark (default: all three)")
    reproduce.add_argument("--scale", choices=SCALES, default=_default(function, "scale"),
                           help=f"sizes of runs and baselines; paper = Table 2 (default: {_default(function, 'scale')})")
    reproduce.add_argument("--runs", type=int, default=_default(function, "n_runs"),
                           help=f"GPRL runs per benchmark, seeds 0, 1, ... (default: {_default(function, 'n_runs')})")
    reproduce.add_argument("--workers", type=int, default=_default(function, "workers"),
                           help=f"local processes for the runs, each with its share of the cores (default: {_default(function, 'workers')})")
    reproduce.add_argument("--out", type=Path, default=Path(_default(function, "out")),
                           help=f"results directory; rerun the same command to resume (default: {_default(function, 'out')})")
    reproduce.add_argument("--vary-model", action="store_true",
                           help="also --runs runs that each collect their own data and fit their own model, reported separately")
    reproduce.add_argument("--report-only", action="store_true",
                           help="run nothing: rebuild OUT/REPORT.md, its tables and figures from the run directories there")
    _add_backend(reproduce, "the runs as Ray tasks, the shared data and model in Ray's object store; replaces --workers")
    _add_progress(reproduce)
    reproduce.set_defaults(handler=handlers.reproduce)


def _add_export(commands: argparse._SubParsersAction, handlers: object) -> None:
    export = commands.add_parser("export", help="a front entry as code: Python (numpy), C99 or IEC 61131-3 Structured Text")
    export.add_argument("front", type=Path, help="a front.json (gprl-front/1)")
    export.add_argument("--entry", type=float, default=None, metavar="COMPLEXITY",
                        help="the entry's complexity (default: the entry with the best model return)")
    export.add_argument("--to", choices=("python", "c", "st"), required=True, help="the target language")
    export.add_argument("--name", default=None,
                        help="the function's name (default: policy, gprl_policy, GPRL_POLICY)")
    export.add_argument("-o", "--out", type=Path, default=None, help="write the code to this file (default: print it)")
    export.set_defaults(handler=handlers.export)


def _add_baseline(commands: argparse._SubParsersAction, handlers: object) -> None:
    baseline = commands.add_parser("baseline", help="train a paper baseline on a run's data, model and fitness")
    baseline.add_argument("name", choices=("nn-policy", "sr"),
                          help="nn-policy: the paper's NN policy, trained by CMA-ES; sr: symbolic regression "
                               "imitating it (needs nn-policy first)")
    baseline.add_argument("run", type=Path, help="a gprl run directory (config.json, data.parquet, model/)")
    function = "gprl.cli.baseline:run_nn_baseline"
    baseline.add_argument("--generations", type=int, default=None,
                          help=f"nn-policy: CMA-ES iterations (default: {_default(function, 'n_generations')}); "
                               "sr: GP generations (default: Table 2's at the run's scale)")
    baseline.add_argument("--population-size", type=int, default=None,
                          help="nn-policy: samples per iteration (default: CMA-ES' 4 + 3 ln n); sr: GP population "
                               "(default: Table 2's at the run's scale)")
    baseline.add_argument("--samples", type=int, default=None, help="sr: size of D̂ (default: Table 2's at the run's scale)")
    baseline.add_argument("--seed", type=int, default=None, help=f"seeds CMA-ES or the GP (default: {_default(function, 'seed')}); the start states are the run's")
    _add_progress(baseline)
    baseline.set_defaults(handler=handlers.baseline)


#: the options that select the columns of a data file from another tool (gprl.data.ColumnLayout's fields)
COLUMN_OPTIONS = ("states", "actions", "next_states", "reward_column", "terminal_column", "episode_column", "step_column")
#: the options that supply the metadata such a file lacks (keyword arguments of gprl.Transitions.load)
METADATA_OPTIONS = ("state_names", "action_names", "action_low", "action_high")


def _add_data_columns(parser: argparse.ArgumentParser, data: str, *, benchmark: bool) -> None:
    """Options for a CSV/Parquet file from another tool: its columns and the metadata it lacks."""
    group = parser.add_argument_group(
        f"a {data} file from another tool (any column names, no gprl metadata; docs/own-data.md)")
    if benchmark:
        group.add_argument("--benchmark", default=None, metavar="NAME",
                           help="the benchmark the data come from: its states, actions, bounds, reward and physics "
                                f"apply, and the data must match them ({BENCHMARK_HELP}; default: the file's, else none)")
    columns = (
        ("--states", "the state columns (default: the state_<name> columns)"),
        ("--actions", "the action columns (default: the action_<name> columns)"),
        ("--next-states", "the columns of the state after the step, in the order of --states"),
    )
    for flag, what in columns:
        group.add_argument(flag, default=None, metavar="COL,...", help=what)
    single = (
        ("--reward-column", "the reward of the transition (default: reward)"),
        ("--terminal-column", "whether the next state is absorbing: bool, 0/1 or true/false (default: terminal if "
                              "present, else never)"),
        ("--episode-column", "the trajectory id (default: episode if present, else all rows are one recording)"),
        ("--step-column", "the time step within an episode (default: step if present, else the row order)"),
    )
    for flag, what in single:
        group.add_argument(flag, default=None, metavar="COL", help=what)
    group.add_argument("--state-names", default=None, metavar="NAME,...",
                       help="names of the selected state columns, which policies use as variables (default: the "
                            "column names; with a benchmark, its names)")
    group.add_argument("--action-names", default=None, metavar="NAME,...",
                       help="names of the selected action columns (default: the column names)")
    group.add_argument("--action-low", default=None, metavar="X,...",
                       help="lower bound of each action (default: the benchmark's, else the data's minimum, with a warning)")
    group.add_argument("--action-high", default=None, metavar="X,...",
                       help="upper bound of each action (default: the benchmark's, else the data's maximum, with a warning)")


def _add_backend(parser: argparse.ArgumentParser, what_ray_does: str) -> None:
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help=f"local: this process (default); ray: {what_ray_does}")
    parser.add_argument("--address", default=None,
                        help="the Ray cluster to join (auto, host:6379 or ray://host:10001; default: RAY_ADDRESS, "
                             "else start a local instance)")


def _default(function: str, parameter: str) -> object:
    """The default of ``parameter`` in the library function the flag feeds (stated once, there)."""
    defaults = _literal_defaults(function)
    if parameter not in defaults:
        raise LookupError(f"{function} has no parameter {parameter!r} with a default")
    return defaults[parameter]


@functools.cache
def _literal_defaults(function: str) -> dict[str, object]:
    """``{parameter: default}`` of ``module:function``, read from its source with ``ast`` (once
    per function), so ``gprl --help`` imports no torch or pandas."""
    import ast
    import importlib.util

    module, _, name = function.partition(":")
    source = Path(importlib.util.find_spec(module).origin).read_text(encoding="utf-8")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef) and node.name == name:
            arguments = node.args
            positional = arguments.posonlyargs + arguments.args
            pairs = list(zip(positional[len(positional) - len(arguments.defaults):], arguments.defaults))
            pairs += [(a, d) for a, d in zip(arguments.kwonlyargs, arguments.kw_defaults) if d is not None]
            literals = {}
            for argument, default in pairs:
                try:
                    literals[argument.arg] = ast.literal_eval(default)
                except ValueError:  # a default that is a name or call: not a flag's default
                    pass
            return literals
    raise LookupError(f"{module} has no function {name!r}")


def given(arguments: argparse.Namespace, *names: str) -> dict[str, object]:
    """The flags among ``names`` the user gave (None means not given: the library's default holds)."""
    return {name: getattr(arguments, name) for name in names if getattr(arguments, name) is not None}


def _add_progress(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (they are shown by default)")


def _names(text: str) -> tuple[str, ...]:
    names = tuple(name.strip() for name in text.split(","))
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated names like cos_theta,sin_theta, got {text!r}")
    return names


if __name__ == "__main__":
    raise SystemExit(main())
