"""Tests of gprl.data.validation: errors name the column and row of the bad cell."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pandas as pd
import pytest

from gprl.data import Transitions


def _set(frame: pd.DataFrame, column: str, row: int, value: object) -> pd.DataFrame:
    """A copy of ``frame`` with one cell replaced, the column widened to object if needed."""
    frame = frame.copy()
    try:
        frame.loc[row, column] = value
    except (TypeError, ValueError):
        frame = frame.astype({column: object})
        frame.loc[row, column] = value
    return frame


BROKEN_TABLES = {
    "nan": (
        lambda f: _set(f, "state_x", 4, np.nan),
        "column 'state_x' has a missing or non-finite value (nan) in row 4",
    ),
    "inf": (
        lambda f: _set(f, "reward", 2, np.inf),
        "column 'reward' has a missing or non-finite value (inf) in row 2",
    ),
    "text": (
        lambda f: _set(f, "action_force", 1, "abc"),
        "column 'action_force' must be numeric, but row 1 holds 'abc'",
    ),
    "terminal": (
        lambda f: _set(f, "terminal", 3, 2),
        "column 'terminal' must be bool or 0/1, but row 3 holds 2",
    ),
    "episode": (
        lambda f: _set(f, "episode", 5, 1.5),
        "column 'episode' must hold integers, but row 5 holds 1.5",
    ),
    "missing": (
        lambda f: f.drop(columns="reward"),
        "is missing columns ['reward']; expected exactly ['episode', 'step', 'state_x', 'state_x_dot', "
        "'action_force', 'reward', 'next_state_x', 'next_state_x_dot', 'terminal']",
    ),
    "extra": (lambda f: f.assign(comment=1), "has unexpected columns ['comment']"),
    "chain": (
        lambda f: _set(f, "next_state_x_dot", 1, 99.0),
        "next states do not chain in episode 0: column 'next_state_x_dot' of row 1 is 99.0, but column "
        "'state_x_dot' of row 2",
    ),
    "steps": (
        lambda f: _set(f, "step", 2, 1),
        "column 'step' must increase within an episode, but in episode 0 row 2 has step 1 "
        "after step 1 in row 1",
    ),
    "interleaved": (
        lambda f: f.iloc[[0, 3, 1, 2, 4, 5]],
        "the rows of episode 0 are not contiguous (row 0 and row 2 are separated by other episodes)",
    ),
}


@pytest.mark.parametrize("case", list(BROKEN_TABLES), ids=list(BROKEN_TABLES))
def test_validation_errors_name_the_column_and_row(tiny_frame: pd.DataFrame, case: str) -> None:
    break_table, message = BROKEN_TABLES[case]
    with pytest.raises(ValueError, match=re.escape(message)):
        Transitions.from_frame(
            break_table(tiny_frame),
            state_names=("x", "x_dot"),
            action_names=("force",),
            action_low=(-1.0,),
            action_high=(1.0,),
        )


def test_chaining_is_not_required_across_a_gap_in_steps(tiny_frame: pd.DataFrame) -> None:
    frame = _set(tiny_frame.drop(index=1), "next_state_x", 0, 42.0)
    assert len(Transitions.from_frame(frame, action_low=[-1.0], action_high=[1.0])) == 5


def test_from_frame_accepts_columns_in_any_order_and_zero_one_terminals(
    tiny_frame: pd.DataFrame,
) -> None:
    shuffled = tiny_frame[tiny_frame.columns[::-1]].assign(
        terminal=tiny_frame["terminal"].astype(int)
    )
    data = Transitions.from_frame(
        shuffled,
        state_names=("x", "x_dot"),
        action_names=("force",),
        action_low=[-1.0],
        action_high=[1.0],
    )
    assert list(data.frame.columns) == list(tiny_frame.columns) and data.terminals.tolist()[-1]


def test_constructor_rejects_non_canonical_dtypes(tiny_frame: pd.DataFrame) -> None:
    frame = tiny_frame.astype({"state_x": np.float32})
    with pytest.raises(
        ValueError, match=re.escape("column 'state_x' must have dtype float64, got float32")
    ):
        Transitions(frame, ("x", "x_dot"), ("force",), (-1.0,), (1.0,))


def test_transitions_do_not_change_when_the_source_frame_is_edited(
    tiny_frame: pd.DataFrame,
) -> None:
    data = Transitions.from_frame(tiny_frame, action_low=[-1.0], action_high=[1.0])
    canonical = data.frame
    rebuilt = Transitions(
        canonical, data.state_names, data.action_names, data.action_low, data.action_high
    )
    canonical.loc[0, "state_x"] = 123.0
    assert rebuilt.states[0, 0] == 0.0


def test_env_kwargs_must_be_json_serialisable(tiny_transitions: Transitions) -> None:
    with pytest.raises(TypeError, match=re.escape("env_kwargs['physics']")):
        dataclasses.replace(tiny_transitions, env_kwargs={"physics": object()})
