"""Tables from other tools: a ColumnLayout selects their columns, a benchmark checks their names."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gprl.data import ColumnLayout, Transitions, collect_transitions

# cart-pole's canonical columns -> the names another tool gave them
FOREIGN = {"episode": "trial", "step": "k", "state_theta": "angle", "state_theta_dot": "angular_velocity",
           "state_rho": "position", "state_rho_dot": "velocity", "action_force": "F", "reward": "r",
           "next_state_theta": "angle_next", "next_state_theta_dot": "angular_velocity_next",
           "next_state_rho": "position_next", "next_state_rho_dot": "velocity_next", "terminal": "failed"}
LAYOUT = ColumnLayout(states=("position", "velocity", "angle", "angular_velocity"), actions=("F",),
                      next_states=("position_next", "velocity_next", "angle_next", "angular_velocity_next"),
                      reward="r", terminal="failed", episode="trial", step="k")
NAMES = {"state_names": ("rho", "rho_dot", "theta", "theta_dot"), "action_names": ("force",)}


@pytest.fixture(scope="module")
def cart_pole() -> Transitions:
    return collect_transitions("cart-pole", 400, seed=0, progress=False)


@pytest.fixture
def export(cart_pole: Transitions) -> pd.DataFrame:
    """The cart-pole data as another tool writes them: its own names and order, an extra column."""
    frame = cart_pole.frame.rename(columns=FOREIGN)
    frame.insert(3, "operator_note", "ok")
    return frame[list(reversed(frame.columns))]


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_file_from_another_tool_loads_as_the_data_it_holds(tmp_path: Path, cart_pole, export, suffix) -> None:
    path = tmp_path / f"export{suffix}"
    export.to_csv(path, index=False) if suffix == ".csv" else export.to_parquet(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the benchmark gives the action bounds: no warning
        loaded = Transitions.load(path, columns=LAYOUT, benchmark="cart-pole", **NAMES)
    pd.testing.assert_frame_equal(loaded.frame, cart_pole.frame, check_exact=True)
    # the benchmark's id, its state order and its bounds (the physics' arguments are its defaults)
    assert {**loaded.metadata(), "env_kwargs": None} == {**cart_pole.metadata(), "env_kwargs": None}
    assert loaded.state_names == ("theta", "theta_dot", "rho", "rho_dot") and loaded.env_kwargs == {}


def test_names_default_to_the_columns_and_flags_to_none(export: pd.DataFrame) -> None:
    plant = export.drop(columns=["failed", "trial", "k"]).iloc[:100]  # one episode, in time order
    data = Transitions.from_frame(plant, columns={"states": ["angle", "position"], "actions": ["F"],
                                                  "next_states": ["angle_next", "position_next"], "reward": "r"},
                                  action_low=[-1.0], action_high=[1.0])
    assert data.state_names == ("angle", "position") and data.action_names == ("F",)
    assert data.n_episodes == 1 and data.steps.tolist() == list(range(100)) and not data.terminals.any()
    assert data.benchmark is None and data.history == 0


def test_roles_not_selected_keep_the_canonical_columns(tiny_frame: pd.DataFrame) -> None:
    frame = tiny_frame.rename(columns={"reward": "cost", "terminal": "done"}).assign(comment="x")
    data = Transitions.from_frame(frame, columns=ColumnLayout(reward="cost", terminal="done"),
                                  action_low=[-1.0], action_high=[1.0])
    assert data.state_names == ("x", "x_dot") and data.action_names == ("force",)
    assert data.rewards.tolist() == tiny_frame["reward"].tolist()
    assert data.terminals.tolist() == tiny_frame["terminal"].tolist()


def test_without_a_benchmark_the_bounds_come_from_the_data_with_a_warning(export: pd.DataFrame) -> None:
    with pytest.warns(UserWarning, match=re.escape("(--action-low and --action-high on the command line)")):
        data = Transitions.from_frame(export, columns=LAYOUT)
    assert data.action_low[0] == export["F"].min()


def test_a_benchmark_puts_the_data_in_its_order(export: pd.DataFrame) -> None:
    layout = ColumnLayout(states=("angle", "angular_velocity", "position", "velocity")[::-1], actions=("F",),
                          next_states=("angle_next", "angular_velocity_next", "position_next", "velocity_next")[::-1],
                          reward="r", terminal="failed", episode="trial", step="k")
    data = Transitions.from_frame(export, columns=layout, benchmark="gprl/CartPole-v0",
                                  state_names=("rho_dot", "rho", "theta_dot", "theta"), action_names=("force",))
    assert data.state_names == ("theta", "theta_dot", "rho", "rho_dot")
    np.testing.assert_array_equal(data.states[:, 0], export["angle"].to_numpy())


def with_cell(frame: pd.DataFrame, column: str, row: int, value: object) -> pd.DataFrame:
    frame = frame.copy()
    frame[column] = frame[column].astype(object)
    frame.loc[row, column] = value
    return frame


@pytest.mark.parametrize("change, message", [
    (lambda f: f.drop(columns="F"), "the table has no column 'F' (selected as an action by --actions (actions=))"),
    (lambda f: f.rename(columns={"angle": "Angle"}), "Did you mean 'Angle'"),
    (lambda f: with_cell(f, "velocity", 17, "high"), "column 'velocity' must be numeric, but row 17 holds 'high'"),
    (lambda f: with_cell(f, "angle_next", 9, np.nan),
     "column 'angle_next' has a missing or non-finite value (nan) in row 9"),
    (lambda f: with_cell(f, "r", 3, np.inf), "column 'r' has a missing or non-finite value (inf) in row 3"),
    (lambda f: with_cell(f, "failed", 5, "maybe"), "column 'failed' must be bool or 0/1, but row 5 holds 'maybe'"),
    (lambda f: with_cell(f, "trial", 2, 0.5), "column 'trial' must hold integers, but row 2 holds 0.5"),
    (lambda f: f.assign(angle_next=f["angle_next"] + 1.0),
     "next states do not chain in episode 0: column 'angle_next' of row 0"),
], ids=["missing", "suggestion", "non-numeric", "nan", "inf", "terminal", "episode", "chaining"])
def test_a_bad_column_is_named_as_the_file_names_it(export: pd.DataFrame, change, message) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        Transitions.from_frame(change(export), columns=LAYOUT, benchmark="cart-pole", **NAMES)


@pytest.mark.parametrize("layout, names, message", [
    ({"actions": ("angle",)}, {}, "column 'angle' is selected as a state by --states (states=) and as an action by "
                                  "--actions (actions=)"),
    ({"reward": "position"}, {}, "column 'position' is selected as a state by --states (states=) and as the reward "
                                 "by --reward-column (reward=)"),
    ({"states": ("angle", "angle", "position", "velocity")}, {}, "column 'angle' is selected twice by --states"),
    ({"next_states": ("angle_next",)}, {}, "--next-states (next_states=) selects 1 column(s) but --states (states=) "
                                           "selects 4"),
    ({}, {"state_names": ("theta",)}, "--state-names (state_names=) gives 1 name(s) (theta) but --states (states=) "
                                      "selects 4 column(s)"),
    ({"states": ("angle",), "next_states": ("angle_next",)}, {"state_names": ("theta",)},
     "gprl/CartPole-v0 has 4 state(s) (theta, theta_dot, rho, rho_dot), but the data have 1 (theta); select one "
     "column per state of the benchmark with --states"),
    ({}, {"state_names": ("x", "x_dot", "theta", "theta_dot")},
     "gprl/CartPole-v0 names its states theta, theta_dot, rho, rho_dot, but the data have x, x_dot; give the "
     "selected columns the benchmark's names, in the order selected: --state-names theta,theta_dot,rho,rho_dot"),
    ({}, {"action_names": ("push",)}, "names its actions force, but the data have push"),
], ids=["state-and-action", "state-and-reward", "twice", "next-count", "name-count", "benchmark-count",
        "benchmark-names", "benchmark-actions"])
def test_an_inconsistent_selection_is_refused(export: pd.DataFrame, layout, names, message) -> None:
    fields = {field: getattr(LAYOUT, field) for field in LAYOUT.__dataclass_fields__}
    with pytest.raises(ValueError, match=re.escape(message)):
        Transitions.from_frame(export, columns={**fields, **layout}, benchmark="cart-pole", **{**NAMES, **names})


def test_states_need_their_next_states() -> None:
    with pytest.raises(ValueError, match=re.escape("--states (states=) needs --next-states (next_states=) too")):
        ColumnLayout(states=("a",), actions=("b",))


def test_too_many_selected_columns_are_refused_by_the_limit(export: pd.DataFrame, monkeypatch) -> None:
    monkeypatch.setenv("GPRL_MAX_VARIABLES", "3")
    with pytest.raises(ValueError, match=re.escape("the number of columns --states (states=) selects is 4, more than "
                                                   "the limit of 3 variables (raise it with GPRL_MAX_VARIABLES=N)")):
        Transitions.from_frame(export, columns=LAYOUT, benchmark="cart-pole", **NAMES)


def test_one_recording_without_an_episode_column_points_to_it(export: pd.DataFrame) -> None:
    fields = {field: getattr(LAYOUT, field) for field in LAYOUT.__dataclass_fields__}
    with pytest.raises(ValueError, match=re.escape("select the column that numbers them (--episode-column")):
        Transitions.from_frame(export, columns={**fields, "episode": None, "step": None}, benchmark="cart-pole",
                               **NAMES)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_column_name_twice_in_a_file_is_refused(tmp_path: Path, export: pd.DataFrame, suffix: str) -> None:
    path = tmp_path / f"twice{suffix}"
    frame = export.set_axis(["angle" if c == "operator_note" else c for c in export.columns], axis=1)
    if suffix == ".csv":
        frame.to_csv(path, index=False)  # pandas reads the second 'angle' back as 'angle.1'
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_arrays([pa.array(frame.iloc[:, i]) for i in range(frame.shape[1])],
                                            names=list(frame.columns)), path)
    with pytest.raises(ValueError, match=re.escape(f"{path} has 2 columns named 'angle'")):
        Transitions.load(path, columns=LAYOUT, benchmark="cart-pole", **NAMES)


def test_a_file_of_one_benchmark_is_not_read_as_another(tmp_path: Path, cart_pole: Transitions) -> None:
    path = cart_pole.save(tmp_path / "cart-pole.parquet")
    assert Transitions.load(path, benchmark="cart-pole") == cart_pole  # its alias is the same benchmark
    with pytest.raises(ValueError, match=re.escape("its metadata says it holds gprl/CartPole-v0 data, but "
                                                   "gprl/MountainCar-v0 was asked for")):
        Transitions.load(path, benchmark="mountain-car")
