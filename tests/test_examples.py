"""Every example's ``--quick`` run, in-process, and the shared command line and summary."""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest

import gprl

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
EXAMPLE_NAMES = ("mountain_car_fronts", "cart_pole_fronts")
SEED_FILES = ("front.json", "history.csv", "front_real.csv", "model_errors.csv")


@pytest.fixture(scope="module", autouse=True)
def examples_path() -> Iterator[Path]:
    """Put ``examples/`` on ``sys.path``, as running a script there does, for ``_common``."""
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(EXAMPLES))
        yield EXAMPLES


def load_example(name: str) -> ModuleType:
    return importlib.import_module(name)


@dataclass(frozen=True)
class QuickRun:
    module: ModuleType
    out: Path
    summary: pd.DataFrame
    printed: str


@pytest.fixture(scope="module", params=EXAMPLE_NAMES)
def quick_run(request: pytest.FixtureRequest, examples_path: Path,
              tmp_path_factory: pytest.TempPathFactory) -> QuickRun:
    """Each example's ``main(["--quick", "--out", ...])``, run once for all tests below."""
    module = load_example(request.param)
    out = tmp_path_factory.mktemp(request.param)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        summary = module.main(["--quick", "--out", str(out)])
    return QuickRun(module, out, summary, printed.getvalue())


def test_quick_run_writes_every_result_file(quick_run: QuickRun) -> None:
    for file in ("config.json", "summary.csv", "fronts.png"):
        assert (quick_run.out / file).is_file(), file
    for file in SEED_FILES:
        assert (quick_run.out / "seed_0" / file).is_file(), file


def test_quick_run_front_loads_and_matches_its_evaluation(quick_run: QuickRun) -> None:
    front = gprl.load_front(quick_run.out / "seed_0" / "front.json")
    front_real = pd.read_csv(quick_run.out / "seed_0" / "front_real.csv")

    assert len(front) > 0
    assert list(front_real["complexity"]) == [entry.complexity for entry in front]


def test_quick_run_prints_and_saves_the_summary(quick_run: QuickRun) -> None:
    saved = pd.read_csv(quick_run.out / "summary.csv")

    assert list(saved.columns) == list(quick_run.summary.columns)
    assert len(saved) == len(quick_run.summary) > 0
    assert f"Results in {quick_run.out}" in quick_run.printed


def test_saved_config_is_the_quick_config(quick_run: QuickRun) -> None:
    saved = json.loads((quick_run.out / "config.json").read_text(encoding="utf-8"))
    config_class = next(value for key, value in vars(quick_run.module).items() if key.endswith("Fronts"))
    rebuilt = config_class(**{key: tuple(value) if isinstance(value, list) else value
                              for key, value in saved.items()})

    assert rebuilt == dataclasses.replace(config_class(), **quick_run.module.QUICK)


def test_unknown_flag_is_a_clear_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    module = load_example("mountain_car_fronts")
    with pytest.raises(SystemExit) as raised:
        module.main(["--quick", "--population-sise", "5"])

    assert raised.value.code == 2
    error = capsys.readouterr().err
    assert "unrecognized arguments: --population-sise 5" in error
    assert "did you mean --population-size?" in error


def test_explicit_flags_override_quick_values() -> None:
    common = load_example("_common")
    module = load_example("cart_pole_fronts")

    config, out = common.parse_config(
        module.CartPoleFronts,
        ["--quick", "--seeds", "3", "4", "--max-epochs", "none", "--out", "somewhere"],
        quick=module.QUICK,
        default_out="unused",
    )

    assert config.seeds == (3, 4)
    assert config.max_epochs is None
    assert config.population_size == module.QUICK["population_size"]
    assert out == Path("somewhere")


def test_flag_of_the_wrong_type_names_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    module = load_example("mountain_car_fronts")
    with pytest.raises(SystemExit):
        module.main(["--n-generations", "many"])

    assert re.search(r"--n-generations: invalid int value: 'many'", capsys.readouterr().err)


def test_help_describes_every_field(capsys: pytest.CaptureFixture[str]) -> None:
    module = load_example("mountain_car_fronts")
    with pytest.raises(SystemExit):
        module.main(["--help"])

    text = capsys.readouterr().out
    assert "--eval-seed-offset" in text
    assert "never the ones the search was scored on" in " ".join(text.split())


def test_summary_takes_medians_of_the_best_policy_up_to_each_complexity() -> None:
    common = load_example("_common")

    def front(rows: list[tuple[float, float, float]]) -> pd.DataFrame:
        return pd.DataFrame({
            "complexity": [row[0] for row in rows],
            "model_return": [row[1] for row in rows],
            "real_return": [row[2] for row in rows],
            "success_rate": [1.0] * len(rows),
            "expression": ["x"] * len(rows),
        })

    summary = common.summarise_fronts({
        0: front([(1, -50, -52), (5, -42, -44)]),
        1: front([(3, -45, -46)]),
        2: front([(1, -48, -49), (3, -44, -40)]),
    }).set_index("complexity")

    assert summary["n_seeds"].to_dict() == {1.0: 2, 3.0: 3, 5.0: 3}
    # Complexity 3: seed 0 still offers its complexity-1 policy (-52), seeds 1 and 2 theirs.
    assert summary.loc[3.0, "median_real_return"] == -46
    assert summary.loc[5.0, "median_real_return"] == -44
    assert math.isclose(summary.loc[1.0, "median_model_return"], -49)


def test_unknown_start_state_protocol_lists_the_choices(capsys: pytest.CaptureFixture[str]) -> None:
    module = load_example("cart_pole_fronts")
    with pytest.raises(SystemExit):
        module.main(["--start-states", "dta"])

    assert "invalid choice: 'dta' (choose from 'initial', 'data')" in capsys.readouterr().err


def test_local_search_ablation_shares_one_model_and_resumes(tmp_path: Path) -> None:
    ablation = load_example("local_search_ablation")
    arguments = ["--quick", "--out", str(tmp_path), "--benchmarks", "mountain-car", "--seeds", "0", "1"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert ablation.main(arguments) == 0
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert sorted(zip(runs["variant"], runs["seed"])) == [("paper", 0), ("paper", 1), ("tournament", 0), ("tournament", 1)]
    slug = tmp_path / gprl.envs.registry.get_benchmark("mountain-car").slug
    weights = {(slug / name / "model" / "weights.pt").read_bytes()
               for name in ("shared", "paper-seed0", "paper-seed1", "tournament-seed0", "tournament-seed1")}
    assert len(weights) == 1  # every run scored on the one world model
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert set(summary["variant"]) == {"paper", "tournament"} and (summary["n_seeds"] <= 2).all()
    before = (slug / "paper-seed0" / "front.json").stat().st_mtime_ns
    with contextlib.redirect_stdout(io.StringIO()):
        assert ablation.main(arguments) == 0  # finished runs are read back, not rerun
    assert (slug / "paper-seed0" / "front.json").stat().st_mtime_ns == before


def test_industrial_benchmark_experiment_shares_one_model_and_lists_the_figure_policies(tmp_path: Path) -> None:
    experiment = load_example("industrial_benchmark")
    arguments = ["--quick", "--out", str(tmp_path), "--seeds", "0", "1", "--world-model", "rolling"]
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        assert experiment.main(arguments) == 0
    assert "165.5 per step" in printed.getvalue()
    weights = {(tmp_path / name / "model" / "weights.pt").read_bytes() for name in ("shared", "seed0", "seed1")}
    assert len(weights) == 1  # both runs searched the one world model
    assert json.loads((tmp_path / "seed1" / "config.json").read_text())["world_model"] == "rolling"
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert runs["seed"].tolist() == [0, 1] and (runs["best_real_cost"] > 0).all()
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert (summary["median_model_cost"] > 0).all() and summary["complexity"].is_monotonic_increasing
    assert (tmp_path / "policies_21_29.md").read_text().startswith("# IB policies of complexity 21-29")


def test_reproduce_paper_example_writes_the_report(tmp_path: Path) -> None:
    example = load_example("reproduce_paper")
    with contextlib.redirect_stdout(io.StringIO()):
        report = example.main(["--quick", "--out", str(tmp_path)])
    text = report.read_text()
    assert "## gprl/MountainCar-v0" in text and "2 finished GPRL runs" in text
    assert (tmp_path / "mountain-car" / "fig_real_fronts.png").is_file()


def test_ensemble_uncertainty_example_puts_every_entry_and_the_nn_on_the_gap_figure(tmp_path: Path) -> None:
    example = load_example("ensemble_uncertainty")
    with contextlib.redirect_stdout(io.StringIO()):
        assert example.main(["--quick", "--benchmarks", "cart-pole", "--out", str(tmp_path), "--no-progress"]) == 0
    points = pd.read_csv(tmp_path / "points.csv")
    assert set(points["policy"]) == {"GPRL", "NN"} and (points["member_spread"] > 0).all()
    assert (points["gap"] == points["model_return"] - points["real_return"]).all()
    assert (tmp_path / "fig_gap_vs_spread.png").stat().st_size > 10_000
    assert gprl.load_front(tmp_path / "cart-pole" / "front.json").has_member_returns
