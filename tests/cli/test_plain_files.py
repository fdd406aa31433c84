"""Plain CSV and Parquet files from other tools on the command line: the columns are selected
with options, the benchmark named with one, and every bad file is one line and exit 2.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import gprl
from gprl.cli.main import build_parser, main
from tests.data.test_columns import with_cell

TANK = ["--states", "Level,Inflow", "--actions", "Valve", "--next-states", "Level_next,Inflow_next",
        "--reward-column", "cost", "--episode-column", "run", "--step-column", "t"]
FAST_FIT = ["--max-epochs", "2", "--rollout-steps", "5", "--no-progress"]
CART_POLE = ["--states", "position,velocity,angle,angular_velocity", "--state-names", "rho,rho_dot,theta,theta_dot",
             "--next-states", "position_next,velocity_next,angle_next,angular_velocity_next", "--actions", "F",
             "--action-names", "force", "--reward-column", "r", "--terminal-column", "failed",
             "--episode-column", "trial", "--step-column", "k"]
FOREIGN = {"episode": "trial", "step": "k", "state_theta": "angle", "state_theta_dot": "angular_velocity",
           "state_rho": "position", "state_rho_dot": "velocity", "action_force": "F", "reward": "r",
           "next_state_theta": "angle_next", "next_state_theta_dot": "angular_velocity_next",
           "next_state_rho": "position_next", "next_state_rho_dot": "velocity_next", "terminal": "failed"}


def tank_export(n_episodes: int = 8, n_steps: int = 25) -> pd.DataFrame:
    """A toy tank plant as a historian exports it: its own column names, a tag column, no sidecar."""
    rng = np.random.default_rng(0)
    rows = []
    for episode in range(n_episodes):
        level, inflow = rng.uniform(0.5, 1.5), 0.0
        for step in range(n_steps):
            valve = rng.uniform(0.0, 1.0)
            next_inflow = 0.8 * inflow + 0.2 * valve
            next_level = level + 0.1 * (next_inflow - 0.3 * np.sqrt(level))
            rows.append({"run": episode, "t": step, "tag": "FIC-101", "Level": level, "Inflow": inflow,
                         "Valve": valve, "cost": -abs(next_level - 1.0), "Level_next": next_level,
                         "Inflow_next": next_inflow})
            level, inflow = next_level, next_inflow
    return pd.DataFrame(rows)


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_fit_trains_a_model_on_a_plain_file_with_its_own_column_names(tmp_path, capsys, suffix) -> None:
    path = tmp_path / f"tank{suffix}"
    frame = tank_export()
    frame.to_csv(path, index=False) if suffix == ".csv" else frame.to_parquet(path)
    arguments = ["fit", str(path), *TANK, "--state-names", "level,inflow", "--action-low", "0", "--action-high", "1",
                 *FAST_FIT, "-o", str(tmp_path / "model")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the bounds are given: no warning
        assert main(arguments) == 0
    out = capsys.readouterr().out
    assert "fitted mlp world model on 200 transitions" in out and re.search(r"^\s+reward ", out, re.MULTILINE)
    model = gprl.models.load_model(tmp_path / "model")
    assert model.state_names == ("level", "inflow") and model.action_names == ("Valve",)
    assert model.reward == "learned"  # no benchmark: the reward is learned from the cost column


def test_bounds_left_out_are_taken_from_the_data_with_a_one_line_warning(tmp_path, capsys) -> None:
    path = tmp_path / "tank.parquet"
    tank_export(4, 10).to_parquet(path)
    assert main(["fit", str(path), *TANK, *FAST_FIT, "-o", str(tmp_path / "model")]) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("gprl fit: warning: action bounds were not given") and len(err.splitlines()) == 1
    assert "(--action-low and --action-high on the command line)" in err


@pytest.fixture(scope="module")
def cart_pole_export(tmp_path_factory) -> Path:
    """Cart-pole data written by pandas under another tool's names and column order."""
    data = gprl.collect_transitions("cart-pole", 400, seed=0, progress=False)
    path = tmp_path_factory.mktemp("export") / "cart_pole_export.parquet"
    frame = data.frame.rename(columns=FOREIGN)
    frame[list(reversed(frame.columns))].to_parquet(path)
    return path


def test_fit_with_a_benchmark_uses_its_known_reward(cart_pole_export, tmp_path, capsys) -> None:
    out = tmp_path / "model"
    assert main(["fit", str(cart_pole_export), "--benchmark", "cart-pole", *CART_POLE, *FAST_FIT, "-o", str(out)]) == 0
    model = gprl.models.load_model(out)
    assert model.reward == "known" and model.state_names == ("theta", "theta_dot", "rho", "rho_dot")
    assert "5-step open-loop rollout error" in capsys.readouterr().out  # against the real dynamics


def test_run_and_evaluate_read_a_plain_file_as_their_benchmarks_data(cart_pole_export, tmp_path, capsys) -> None:
    run = tmp_path / "run"
    assert main(["run", "cart-pole", "--scale", "smoke", "--data", str(cart_pole_export), *CART_POLE,
                 "--population-size", "6", "--n-generations", "1", "--n-start-states", "5",
                 "--n-eval-start-states", "3", "--out", str(run), "--no-progress"]) == 0
    saved = gprl.Transitions.load(run / "data.parquet")
    assert saved.benchmark == "gprl/CartPole-v0" and saved.state_names == ("theta", "theta_dot", "rho", "rho_dot")
    capsys.readouterr()
    assert main(["evaluate", str(run / "front.json"), "--start-states", "data", "--data", str(cart_pole_export),
                 *CART_POLE, "--n-start-states", "2", "--no-progress"]) == 0
    assert "real_return" in capsys.readouterr().out


@pytest.mark.parametrize("change, options, message", [
    (lambda f: f.drop(columns="Valve"), [], "tank.csv: the table has no column 'Valve' (selected as an action by "
                                            "--actions (actions=))"),
    (lambda f: f.set_axis([*f.columns[:-1], "Level"], axis=1), [],
     "tank.csv has 2 columns named 'Level' (columns 3, 8, counted from 0)"),
    (lambda f: with_cell(f, "Inflow", 12, "offline"), [], "column 'Inflow' must be numeric, but row 12 holds "
                                                          "'offline'"),
    (lambda f: with_cell(f, "Level_next", 30, np.nan), [], "column 'Level_next' has a missing or non-finite value "
                                                           "(nan) in row 30"),
    (lambda f: with_cell(f, "cost", 4, np.inf), [], "column 'cost' has a missing or non-finite value (inf) in row 4"),
    (lambda f: f, ["--reward-column", "Level"], "column 'Level' is selected as a state by --states (states=) and as "
                                                "the reward by --reward-column (reward=)"),
    (lambda f: f, ["--benchmark", "cart-pole"], "gprl/CartPole-v0 has 4 state(s) (theta, theta_dot, rho, rho_dot), "
                                                "but the data have 2 (Level, Inflow)"),
    (lambda f: f, ["--benchmark", "mountain-car"], "gprl/MountainCar-v0 names its states rho, rho_dot, but the data "
                                                   "have Level, Inflow; give the selected columns the benchmark's "
                                                   "names, in the order selected: --state-names rho,rho_dot"),
    (lambda f: f, ["--next-states", "Level_next"], "--next-states (next_states=) selects 1 column(s) but --states "
                                                   "(states=) selects 2"),
    (lambda f: f, ["--states", "Level,,Inflow"], "--states: expected comma-separated names like a,b,c, got "
                                                 "'Level,,Inflow' (an empty name)"),
    (lambda f: f, ["--action-low", "zero"], "--action-low: expected comma-separated numbers"),
], ids=["missing", "duplicate", "non-numeric", "nan", "inf", "selected-twice", "benchmark-count", "benchmark-names",
        "next-state-count", "empty-name", "bad-bound"])
def test_a_bad_plain_file_is_one_line_naming_the_problem(tmp_path, capsys, change, options, message) -> None:
    path = tmp_path / "tank.csv"
    change(tank_export(2, 20)).to_csv(path, index=False)
    arguments = [*TANK, "--action-low", "0", "--action-high", "1"]
    for flag, value in zip(options[::2], options[1::2]):  # an option given again replaces its value
        if flag in arguments:
            arguments[arguments.index(flag) + 1] = value
        else:
            arguments += [flag, value]
    assert main(["fit", str(path), *arguments, *FAST_FIT, "-o", str(tmp_path / "model")]) == 2
    err = one_line_error(capsys)
    assert err.startswith("gprl fit: error: ") and message in err
    assert not (tmp_path / "model").exists()


def test_too_many_selected_columns_are_refused_by_the_limit(tmp_path, capsys, monkeypatch) -> None:
    path = tmp_path / "tank.parquet"
    tank_export(2, 10).to_parquet(path)
    monkeypatch.setenv("GPRL_MAX_VARIABLES", "1")
    assert main(["fit", str(path), *TANK, *FAST_FIT]) == 2
    assert "more than the limit of 1 variables (raise it with GPRL_MAX_VARIABLES=N)" in one_line_error(capsys)


def test_column_options_without_a_data_file_are_refused(capsys) -> None:
    assert main(["run", "cart-pole", "--states", "angle", "--show-config"]) == 2
    assert one_line_error(capsys) == ("gprl run: error: --states describes the columns of a data file; pass the "
                                      "file with --data.")


def test_the_options_that_messages_point_to_exist(tmp_path, tiny_transitions) -> None:
    """Advice in an error must be followable: every --option it names is one of gprl fit's or run's."""
    from gprl import MLPWorldModel
    from gprl.data import sample_start_states

    messages = []
    for attempt in (lambda: MLPWorldModel().fit(tiny_transitions, validation=tiny_transitions),
                    lambda: sample_start_states("initial", transitions=tiny_transitions, n=2, rng=0),
                    lambda: gprl.Transitions.from_frame(tank_export(1, 3)),
                    lambda: gprl.Transitions.from_frame(tank_export(1, 3), columns={"states": ["Level"]})):
        with pytest.raises(ValueError) as raised:
            attempt()
        messages.append(str(raised.value))
    with pytest.warns(UserWarning) as warned:
        gprl.Transitions.from_frame(tiny_transitions.frame)
    messages.append(str(warned[0].message))
    commands = next(a for a in build_parser()._actions if a.dest == "command").choices
    known = {flag for name in ("fit", "run") for action in commands[name]._actions for flag in action.option_strings}
    named = {flag for message in messages for flag in re.findall(r"--[a-z][a-z-]*", message)}
    assert {"--reward", "--benchmark", "--states", "--next-states", "--action-low", "--start-states"} <= named
    assert named <= known, sorted(named - known)
