"""The report of ``gprl reproduce``: tables, the paper's figures and ``REPORT.md``, from files only.

Everything here reads what the runs and baselines wrote (it never trains or searches), so the
report can be rebuilt at any time from whatever runs exist. Per benchmark directory:

* ``model_fronts.csv`` / ``fig_model_fronts.png`` -- the model penalty (−return) per complexity:
  median and min–max over the runs of each run's best entry of that complexity or simpler,
  the NN policy dashed (the paper's Fig. 3);
* ``fig_sr_regression.png`` -- the SR baseline's regression-error front per action (Fig. 4);
* ``real_fronts.csv`` / ``fig_real_fronts.png`` -- *squashed* real-plant fronts (Fig. 5): for
  each complexity c the best real penalty among a run's entries of complexity ≤ c, median and
  min–max over runs, for GPRL and SR, with the NN policy and the zero action, per start-state
  protocol;
* ``policies.md`` -- every run's equations of complexity 1–15 (21–29 for the IB; Figs. 6–8).

``REPORT.md`` gathers the figures, Tables 1 and 2 from the configs and our numbers next to the
paper's, with the scale and protocol behind each and where they differ.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gprl.atomic import write_text_atomically
from gprl.cli.report_figures import nn_real, plot_model, plot_real, plot_sr
from gprl.cli.run_directory import run_finished
from gprl.envs.registry import get_benchmark
from gprl.search.checkpoint import read_checkpoint
from gprl.settings import ExperimentSettings, sr_settings

POLICY_LEVELS = {0: (1, 15), 30: (21, 29)}  # by history: MC/CPB Figs. 6-7, IB Fig. 8
PAPER_ORDER = ("mountain-car", "cart-pole", "industrial-benchmark")

DIFFERENCES = """## Where this reproduction differs from the paper, and why

* **Scale.** Each section states its scale. `quick` runs are minutes; only `paper` has Table 2's
  populations, generations and start states, and the paper ran ten searches per benchmark.
* **Data and world models are ours.** They follow the paper's protocols (docs/benchmarks.md):
  10,000 random-action transitions for MC and CPB, 100,000 for the IB, per-variable delta MLPs,
  and a recurrent model for the IB. Returns on *our* model are not the paper's model returns.
  Compare shapes and orderings, not third digits.
* **CPB's data start states.** 86 % of our CPB data rows have already failed; the paper's
  generator is a random walk we reconstructed. Failed starts keep their penalty whatever the
  policy does. Every CPB run prints the resulting floor ("floor (no policy does better)"; the
  row "floor of the data starts" of the cart-pole section): 27.56 at γ = 0.97 on the held-out
  starts of both scales, above the paper's 27.1 for its NN. So the paper's own data cannot
  have had that many failed states. Its initial-state numbers (`initial` starts) are the
  cleaner comparison.
* **Real start states.** Every run of an experiment and both baselines are scored on the same
  held-out real start states (the shared seed's), so the real numbers compare policies, not
  start states: on cart-pole's data starts the floor alone moved by 0.45 between two seeds'
  own draws of 1,000 starts, more than the gaps between the methods.
* **The discount.** The paper states γ = 0.985 (MC) and 0.97 (CPB), and also γ = q^{1/(T−1)} with
  q = 0.05 (0.98506 and 0.97019). Searches use the stated values. Real returns are also recorded
  under the formula's (`real_return_quality` in `front_real.csv`).
* **The NN policy's training.** The paper does not say how it trained its nets. Ours are
  trained by CMA-ES on the runs' own fitness; MC and CPB rewards are step functions of the
  weights, so the return has no useful gradient. At equal samples CMA-ES beat random search on
  both (MC −42.6 against −45.0, CPB −28.88 against −29.70; `benchmarks/nn_optimisers.py`,
  `results/issue-9/nn_optimisers.jsonl`). The output layer is linear, scaled to the action range
  and clipped, our reading. The iteration counts are in each `nn_policy.json`.
* **The NN policy's complexity.** It is the complexity of the equivalent equation, counted with
  the paper's weights: 1,681 / 2,481 / 43,683 against the paper's 1,581 / 2,471 / 43,617. No one
  counting rule reproduces all three of the paper's numbers.
* **Symbolic regression.** The regression error is RMSE (the paper does not say). It uses 10
  mutation copies per terminal mutation: the GA listing's N·r_a at Table 2's SR population of
  10,000 would be 10⁶ regressions per generation. Only one SR run per benchmark is made;
  the paper made ten.
* **Whether the NN policy exploits the model.** The paper explains GPRL beating the NN policy on
  the real plant by the net exploiting the model's errors. `benchmarks/model_exploitation.py`
  scores every policy on the real plant from exactly the start states its model penalty was
  computed on; the rows "real − model penalty on the training starts" give the model's error
  as each policy meets it. (The IB's hidden state is not in a data window, so there both the
  plant and the model start from the held-out real branch points, the model from their
  windows.) Where the NN policy's is no larger than GPRL's, there is nothing
  for simpler equations to gain, and the policy with the best model penalty stays the best
  on the real plant: the measured reason where GPRL does not match the NN policy.
"""


# The experiment's settings, written by ``gprl reproduce`` to both (the same dict); the first found wins.
SETTINGS_FILES = ("shared/config.json", "baselines/config.json")
RECENT_GENERATIONS = 20  # the pace an unfinished search's time left is estimated at


def write_report(out: Path, slugs: Sequence[str] = ()) -> Path:
    """Rebuild the tables and figures of ``slugs`` and of every other benchmark directory in
    ``out`` (one with its experiment's settings, see ``SETTINGS_FILES``), and ``out/REPORT.md``;
    returns its path."""
    found = sorted(path.parent.parent.name for pattern in SETTINGS_FILES for path in out.glob(f"*/{pattern}"))
    order = {slug: index for index, slug in enumerate(PAPER_ORDER)}
    names = sorted(dict.fromkeys([*slugs, *found]), key=lambda slug: (order.get(slug, len(order)), slug))
    directories = [out / slug for slug in names if _settings_file(out / slug) is not None]
    sections = [benchmark_section(directory) for directory in directories]
    # reports of other experiments below this one (``--out results/paper``, say), linked
    others = sorted(path.parent.name for path in out.glob("*/REPORT.md"))
    text = "\n".join([
        "# Reproducing Hein, Udluft & Runkler (2018) with gprl", "",
        "Made by `gprl reproduce`; rebuilt from the run directories each time it runs. Penalties are "
        "−return (lower is better); the Industrial Benchmark's are mean costs per step. Real-plant "
        "numbers come from held-out start states (a seed the searches never used).", "",
        *([f"Other reports here: {', '.join(f'[{name}/REPORT.md]({name}/REPORT.md)' for name in others)}.", ""]
          if others else []),
        *_method_tables(directories),
        *sections,
        DIFFERENCES,
    ])
    return write_text_atomically(out / "REPORT.md", text)


def _settings_file(directory: Path) -> Path | None:
    """Where a benchmark directory's experiment settings are: the shared model's, or (in a clone
    of committed results, which leaves the shared data and model out) the baselines' copy."""
    return next((directory / name for name in SETTINGS_FILES if (directory / name).is_file()), None)


def _method_tables(directories: Sequence[Path]) -> list[str]:
    """Tables 1 and 2 of the paper as this reproduction ran them: complexity weights from a
    front file, GP settings from the search's parameters."""
    from gprl.front import load_front
    from gprl.search.estimator import GPRL

    fronts = [path for directory in directories for path in sorted(directory.glob("run-seed*/front.json"))[:1]]
    lines = []
    if fronts:
        weights = load_front(fronts[0]).complexity_weights
        lines += ["Table 1 (complexity weights, as the fronts record them):", "",
                  "| node | weight |", "|---|---|", *[f"| `{key}` | {value:g} |" for key, value in weights.items()], ""]
    from gprl.gp.primitive_set import default_primitive_set

    search = GPRL()
    low, high = default_primitive_set(("x",)).constant_range
    rates = ", ".join(f"{name.removesuffix('_rate')} {value:g}" for name, value in search.rates().items())
    lines += ["Table 2 (GP settings; population, generations and training states per benchmark below):", "",
              "| setting | value |", "|---|---|",
              "| initialisation | grow |", f"| selection | tournament (size {search.tournament_size}) |",
              f"| terminals | state variables, constants from U[{low:g}, {high:g}], true, false |",
              "| functions | + − × ÷ (protected) and or if > < tanh abs |",
              f"| maximal nodes, depth, complexity | {search.max_nodes}, {search.max_depth}, {search.max_complexity:g} |",
              f"| ratios of a new generation | {rates} |",
              f"| local search | {search.local_search} (the paper's: the best of the generation / per complexity) |", ""]
    return lines


def benchmark_section(directory: Path) -> str:
    """One benchmark's tables, figures and Markdown section."""
    config = _settings_file(directory)
    settings = ExperimentSettings.read(config)
    benchmark = get_benchmark(settings.benchmark)
    runs = sorted(path for path in directory.glob("run-seed*") if (path / "front_real.csv").is_file())
    baselines = directory / "baselines"
    nn = json.loads((baselines / "nn_policy.json").read_text()) if (baselines / "nn_policy.json").is_file() else None
    fronts = pd.concat([_front(run).assign(seed=int(run.name.removeprefix("run-seed"))) for run in runs],
                       ignore_index=True) if runs else pd.DataFrame()
    lines = [f"## {benchmark.id}", "", _settings_table(settings, len(runs)), "", *_mixed_starts_lines(runs, settings),
             *unfinished_lines(directory, settings)]
    if fronts.empty:
        return "\n".join([*lines, "No finished run yet.", "", *_baseline_lines(benchmark, nn, directory)])
    model = squashed(fronts, "model_penalty")
    model.to_csv(directory / "model_fronts.csv", index=False)
    real = pd.concat([squashed(fronts, f"real_penalty_{protocol}").assign(start_states=protocol, method="GPRL")
                      for protocol in _protocols(fronts)], ignore_index=True)
    sr = _sr_real(baselines)
    if sr is not None:
        real = pd.concat([real, sr], ignore_index=True)
    real.to_csv(directory / "real_fronts.csv", index=False)
    zero = _zero_action(runs[0])
    figures = [plot_model(directory, model, nn), plot_sr(directory, baselines),
               plot_real(directory, real, nn, zero)]
    _write_policies(directory, fronts, settings)
    lines += ["| figure | file |", "|---|---|"] + [f"| {title} | ![{title}]({directory.name}/{name}) |"
                                                  for title, name in figures if name] + [""]
    lines += _numbers(benchmark, fronts, model, real, nn, zero, _floors(runs[0]), settings, directory)
    lines += _own_model_lines(directory, real)
    return "\n".join(lines)


def _mixed_starts_lines(runs: Sequence[Path], settings: ExperimentSettings) -> list[str]:
    """A warning where runs were scored on other real start states than the baselines (runs made
    before every run of an experiment got the shared seed's)."""
    own = [run.name for run in runs if (run / "config.json").is_file()
           and ExperimentSettings.read(run).evaluation_seed() != settings.evaluation_seed()]
    if not own:
        return []
    return [f"{len(own)} of these runs ({', '.join(own)}) were scored on their own seeds' real start states, not on "
            "the shared ones of the baselines (they were made before gprl scored every run on the same starts), "
            "so their real medians mix start states; the model numbers are unaffected.", ""]


def unfinished_lines(directory: Path, settings: ExperimentSettings) -> list[str]:
    """How far the unfinished searches have got, from their checkpoints: a paper-scale
    experiment is spread over several working sessions, and its report says where it stands."""
    sr_generations = sr_settings(settings.benchmark, settings.scale)["n_generations"]
    searches = [(run.name, run / "checkpoint.json", settings.n_generations)
                for run in sorted(directory.glob("run-seed*")) if not run_finished(run)]
    checkpoints = directory / "baselines" / "sr_checkpoints"
    if not (directory / "baselines" / "sr_summary.json").is_file() and checkpoints.is_dir():
        # one search per action, one after the other: those not begun yet are listed too
        names = get_benchmark(settings.benchmark).action_names or ()
        begun = sorted(path.stem for path in checkpoints.glob("*.json") if not path.name.endswith(".cache.json"))
        searches += [(f"SR baseline, action `{name}`", checkpoints / f"{name}.json", sr_generations)
                     for name in [*names, *(name for name in begun if name not in names)]]
    rows = []
    for name, path, n_generations in searches:
        if not path.is_file():
            rows.append(f"| {name} | not started | | | |")
            continue
        try:
            state = read_checkpoint(path)
            record, generation = state["records"][-1], int(state["generation"])
            best, level = -float(record["best_fitness"]), float(record["best_complexity"])
            hours = float(state["seconds_elapsed"]) / 3600
            recent = [float(item["seconds"]) for item in state["records"][-RECENT_GENERATIONS:]]
        except (ValueError, KeyError, TypeError, IndexError) as error:
            rows.append(f"| {name} | checkpoint not readable ({str(error)[:80]}) | | | |")
            continue
        # the median: a generation that spanned a pause (a stopped process, a suspended laptop) is not the pace
        left = f"{max(n_generations - generation, 0) * float(np.median(recent)) / 3600:.1f} h" if recent else "—"
        rows.append(f"| {name} | {generation:,} of {n_generations:,} | {best:.4g} (complexity {level:g}) | "
                    f"{hours:.1f} h | {left} |")
    if not rows:
        return []
    return ["Unfinished searches (they resume from these checkpoints; the time left is at the median pace of their "
            f"last {RECENT_GENERATIONS} generations here):", "",
            "| search | generation | best penalty so far (model; SR: regression error) | search time | time left |",
            "|---|---|---|---|---|", *rows, ""]


def _own_model_lines(directory: Path, shared_real: pd.DataFrame) -> list[str]:
    """Runs that each fitted their own model (``--vary-model``), beside the shared-model runs."""
    runs = sorted(path for path in directory.glob("own-model-seed*") if (path / "front_real.csv").is_file())
    if not runs:
        return []
    fronts = pd.concat([_front(run).assign(seed=int(run.name.removeprefix("own-model-seed"))) for run in runs],
                       ignore_index=True)
    rows = [f"Varying the model too ({len(runs)} runs, each on its own data and model, seed = run seed):", "",
            "| start states | GPRL squashed median, best level: own models | shared model |", "|---|---|---|"]
    for protocol in _protocols(fronts):
        own = squashed(fronts, f"real_penalty_{protocol}")
        shared = shared_real[(shared_real["start_states"] == protocol) & (shared_real["method"] == "GPRL")]
        rows.append(f"| {protocol} | {own['median'].min():.4g} | {shared['median'].min():.4g} |")
    own_model = squashed(fronts, "model_penalty")
    own_model.to_csv(directory / "own_model_fronts.csv", index=False)
    return [*rows, ""]


def squashed(fronts: pd.DataFrame, column: str) -> pd.DataFrame:
    """Per complexity level: median, min and max over runs of each run's best ``column`` (a
    penalty) among its entries of that complexity or lower."""
    levels = sorted(fronts["complexity"].unique())
    rows = []
    for level in levels:
        best = [float(run.loc[run["complexity"] <= level, column].min()) for _, run in fronts.groupby("seed")
                if (run["complexity"] <= level).any()]
        best = [value for value in best if not math.isnan(value)]
        if best:
            rows.append({"complexity": level, "median": float(np.median(best)), "min": min(best), "max": max(best),
                         "n_runs": len(best)})
    return pd.DataFrame(rows)


def _front(run: Path) -> pd.DataFrame:
    """A run's entries: complexity, model penalty, real penalty per protocol, expression."""
    real = pd.read_csv(run / "front_real.csv")
    table = real.pivot_table(index=["complexity", "model_return", "expression"], columns="start_states",
                             values="real_return", aggfunc="first").reset_index()
    table = table.rename(columns={protocol: f"real_penalty_{protocol}" for protocol in real["start_states"].unique()})
    if "real_return_quality" in real.columns:  # the same rollouts under γ = q^{1/(T-1)}
        quality = real.pivot_table(index=["complexity", "model_return", "expression"], columns="start_states",
                                   values="real_return_quality", aggfunc="first").reset_index()
        quality = quality.rename(columns={protocol: f"quality_penalty_{protocol}" for protocol in real["start_states"].unique()})
        table = table.merge(quality, on=["complexity", "model_return", "expression"])
    for column in table.columns:
        if column.startswith(("real_penalty_", "quality_penalty_")):
            table[column] = -table[column]
    return table.assign(model_penalty=-table["model_return"])


def _protocols(fronts: pd.DataFrame) -> list[str]:
    return [column.removeprefix("real_penalty_") for column in fronts.columns if column.startswith("real_penalty_")]


def _sr_real(baselines: Path) -> pd.DataFrame | None:
    path = baselines / "sr_front_real.csv"
    if not path.is_file():
        return None
    real = pd.read_csv(path)
    parts = []
    for protocol, group in real.groupby("start_states"):
        table = pd.DataFrame({"complexity": group["complexity"], "penalty": -group["real_return"]}).sort_values(
            "complexity")
        table["median"] = table["penalty"].cummin()  # squashed: best of complexity <= c
        parts.append(table.assign(min=table["median"], max=table["median"], n_runs=1, start_states=protocol,
                                  method="SR").drop(columns="penalty"))
    return pd.concat(parts, ignore_index=True)


def _zero_action(run: Path) -> dict[str, float]:
    path = run / "zero_action_real.csv"
    if not path.is_file():
        return {}
    table = pd.read_csv(path)
    return {row.start_states: -float(row.real_return) for row in table.itertuples()}


def _floors(run: Path) -> dict[str, float]:
    """Per start-state protocol, the penalty that starts already failed impose whatever the
    policy does (the ``floor`` row of a run's ``reference_real.csv``), where there is one."""
    path = run / "reference_real.csv"
    if not path.is_file():
        return {}
    table = pd.read_csv(path)
    floors = table[table["policy"].str.startswith("floor")]
    return {row.start_states: -float(row.real_return) for row in floors.itertuples() if row.real_return < 0}


# ---------------------------------------------------------------------- tables and text
def _settings_table(settings: ExperimentSettings, n_runs: int) -> str:
    sizes = sr_settings(settings.benchmark, settings.scale)
    return "\n".join([
        f"Scale `{settings.scale}`, {n_runs} finished GPRL run{'' if n_runs == 1 else 's'} (seeds from 0), world model `{settings.world_model}`, "
        f"start states `{settings.start_states}`.", "",
        "| Table 2 | population | generations | training states / samples |", "|---|---|---|---|",
        f"| GPRL | {settings.population_size:,} | {settings.n_generations:,} | {settings.n_start_states:,} |",
        f"| symbolic regression | {sizes['population_size']:,} | {sizes['n_generations']:,} | {sizes['n_samples']:,} |",
    ])


def _numbers(benchmark: Any, fronts: pd.DataFrame, model: pd.DataFrame, real: pd.DataFrame,
             nn: dict[str, Any] | None, zero: dict[str, float], floors: dict[str, float],
             settings: ExperimentSettings, directory: Path) -> list[str]:
    paper = benchmark.paper_numbers
    from_complexity = paper.get("gprl_from_complexity")
    rows = ["| quantity | gprl | paper |", "|---|---|---|"]
    if nn is not None:
        rows.append(f"| NN policy, model penalty | {-nn['model_return']:.4g} | {paper.get('nn_policy_penalty', '—')} |")
        rows.append(f"| NN policy, complexity of its equation | {nn['complexity']:g} | "
                    f"{paper.get('nn_policy_complexity', '—')} |")
    if from_complexity is not None:
        level = model[model["complexity"] >= from_complexity]
        if len(level):
            rows.append(f"| GPRL median model penalty from complexity {from_complexity} | "
                        f"{level['median'].max():.4g} to {level['median'].min():.4g} | {paper['gprl_median_penalty']} |")
    rows.append(f"| GPRL best model penalty (any run) | {fronts['model_penalty'].min():.4g} | — |")
    for protocol, group in real.groupby("start_states"):
        gprl = group[group["method"] == "GPRL"]
        sr = group[group["method"] == "SR"]
        rows.append(f"| real penalty, {protocol} starts: GPRL median (best level) | {gprl['median'].min():.4g} | — |")
        if f"quality_penalty_{protocol}" in fronts.columns:
            other = squashed(fronts, f"quality_penalty_{protocol}")
            rows.append(f"| the same with γ = 0.05^(1/(T−1)), the paper's other reading | {other['median'].min():.4g} | — |")
        if protocol in floors:
            rows.append(f"| floor of the {protocol} starts: the penalty of those already failed, whatever the policy | "
                        f"{floors[protocol]:.4g} | — |")
        if len(sr):
            rows.append(f"| real penalty, {protocol} starts: SR (best entry) | {sr['median'].min():.4g} | — |")
        if protocol in nn_real(nn):
            rows.append(f"| real penalty, {protocol} starts: NN policy | {nn_real(nn)[protocol]:.4g} | — |")
        if protocol in zero:
            rows.append(f"| real penalty, {protocol} starts: zero action | {zero[protocol]:.4g} | — |")
        if protocol in zero and len(sr):
            better = _levels_where_better(gprl, sr)
            rows.append(f"| complexities where GPRL's squashed median beats SR ({protocol}) | {better} | — |")
        if protocol in nn_real(nn):
            rows.append(f"| complexities where GPRL's squashed median matches or beats the NN policy ({protocol}) | "
                        f"{_levels_at_most(gprl, nn_real(nn)[protocol])} | — |")
    rows += _exploitation_rows(directory, from_complexity or 11)
    timing = directory / "timing.json"
    if timing.is_file():
        seconds = json.loads(timing.read_text()).get(settings.scale)
        if seconds is not None:
            rows.append(f"| wall time of this experiment here | {seconds / 3600:.2f} h | — |")
    return [*rows, "", f"Policies of every run: [{directory.name}/policies.md]({directory.name}/policies.md).", ""]


def _exploitation_rows(directory: Path, from_complexity: float) -> list[str]:
    """Real minus model penalty of each method's policies on the very start states their model
    returns were computed on (``benchmarks/model_exploitation.py`` writes the file): the model's
    error as each policy meets it, the paper's explanation of GPRL beating the NN policy."""
    path = directory / "model_exploitation.json"
    if not path.is_file():
        return []
    record = json.loads(path.read_text(encoding="utf-8"))
    policies = pd.DataFrame(record.get("policies", []), columns=["method", "complexity", "gap"])
    run = str(record.get("run", "")).rsplit("/", 1)[-1] or "a run"
    rows = []
    for method in ("NN", "GPRL", "SR"):
        chosen = policies[policies["method"] == method]
        if method != "NN":
            chosen = chosen[chosen["complexity"] >= from_complexity]
        if len(chosen):
            what = "NN policy" if method == "NN" else f"{method}, median from complexity {from_complexity:g}"
            if method == "GPRL" and record.get("gprl_finished") is False:
                what += f" (the unfinished run at generation {record.get('gprl_generation')})"
            starts = record.get("starts_label") or f"the training starts of {run}"
            rows.append(f"| real − model penalty on {starts} (the model's error as the policy "
                        f"meets it): {what} | {chosen['gap'].median():+.3g} | — |")
    return rows


def _baseline_lines(benchmark: Any, nn: dict[str, Any] | None, directory: Path) -> list[str]:
    """The NN policy's numbers while no GPRL run has finished (its training takes minutes, a
    paper-scale search days), so a reader sees the bar the runs will be held to; with the
    model error measured so far (an unfinished run's checkpoint, ``model_exploitation.json``)."""
    if nn is None:
        return []
    paper = benchmark.paper_numbers
    rows = ["The NN policy baseline, already trained:", "", "| quantity | gprl | paper |", "|---|---|---|",
            f"| NN policy, model penalty | {-nn['model_return']:.4g} | {paper.get('nn_policy_penalty', '—')} |",
            f"| NN policy, complexity of its equation | {nn['complexity']:g} | {paper.get('nn_policy_complexity', '—')} |"]
    rows += [f"| real penalty, {protocol} starts: NN policy | {penalty:.4g} | — |"
             for protocol, penalty in nn_real(nn).items()]
    return [*rows, *_exploitation_rows(directory, 11), ""]


def _levels_where_better(gprl: pd.DataFrame, sr: pd.DataFrame) -> str:
    """The complexities (levels of either front) where GPRL's squashed median is below SR's, as ranges."""
    levels = sorted(set(gprl["complexity"]) | set(sr["complexity"]))
    better = []
    for level in levels:
        ours = gprl.loc[gprl["complexity"] <= level, "median"]
        theirs = sr.loc[sr["complexity"] <= level, "median"]
        better.append(bool(len(ours) and len(theirs) and ours.iloc[-1] < theirs.iloc[-1]))
    return _as_ranges(levels, better)


def _levels_at_most(gprl: pd.DataFrame, penalty: float) -> str:
    """The complexities whose squashed median is at most ``penalty``, runs of consecutive front
    levels as ranges (``5–29``): the paper's claim is "from complexity c on"."""
    levels = gprl.sort_values("complexity")
    return _as_ranges(levels["complexity"].tolist(), (levels["median"] <= penalty).tolist())


def _as_ranges(levels: Sequence[float], good: Sequence[bool]) -> str:
    """Runs of consecutive ``good`` levels as ranges, ``"3–11, 25"``; ``"none"`` if no level is."""
    spans, start = [], None
    for index, (level, ok) in enumerate(zip(levels, good)):
        if ok and start is None:
            start = level
        if start is not None and (not ok or index == len(good) - 1):
            stop = level if ok else levels[index - 1]
            spans.append(f"{start:g}" if stop == start else f"{start:g}–{stop:g}")
            start = None
    return ", ".join(spans) if spans else "none"


def _write_policies(directory: Path, fronts: pd.DataFrame, settings: ExperimentSettings) -> None:
    low, high = POLICY_LEVELS[30 if get_benchmark(settings.benchmark).history else 0]
    chosen = fronts[(fronts["complexity"] >= low) & (fronts["complexity"] <= high)].sort_values(["complexity", "seed"])
    protocols = _protocols(fronts)
    lines = [f"# Policies of complexity {low}-{high}, every run", "",
             "| complexity | seed | model penalty | " + " | ".join(f"real ({p})" for p in protocols) + " | policy |",
             "|---" * (4 + len(protocols)) + "|"]
    for row in chosen.to_dict("records"):
        reals = " | ".join(f"{row[f'real_penalty_{p}']:.4g}" for p in protocols)
        lines.append(f"| {row['complexity']:g} | {row['seed']} | {row['model_penalty']:.4g} | {reals} | "
                     f"`{row['expression']}` |")
    write_text_atomically(directory / "policies.md", "\n".join(lines) + "\n")
