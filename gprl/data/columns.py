"""Column selection: tables from other tools, whose columns have their own names.

A plant historian or a pandas script exports transitions as columns such as ``Level``,
``Valve`` and ``Level_next``, in any order, beside columns gprl has no use for, and without a
gprl sidecar. A :class:`ColumnLayout` says which columns hold what; :func:`select_columns`
turns such a table into the canonical one of :mod:`gprl.data.transitions` and remembers
which file column became which canonical column, so every later error names the column the
user can find in the file. Columns the layout does not select are ignored.

The command line maps ``--states``, ``--actions``, ``--next-states``, ``--reward-column``,
``--terminal-column``, ``--episode-column`` and ``--step-column`` onto the fields of the same
names; ``docs/own-data.md`` documents the layout.
"""

from __future__ import annotations

import difflib
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from gprl.data import validation
from gprl.limits import check_limit

__all__ = ["ColumnLayout", "Selection", "select_columns"]

#: role -> (the ColumnLayout field, the command-line option), for messages
OPTIONS = {
    "states": ("states", "--states"),
    "actions": ("actions", "--actions"),
    "next_states": ("next_states", "--next-states"),
    "reward": ("reward", "--reward-column"),
    "terminal": ("terminal", "--terminal-column"),
    "episode": ("episode", "--episode-column"),
    "step": ("step", "--step-column"),
}
ROLE_WORDS = {"states": "a state", "actions": "an action", "next_states": "a next state", "reward": "the reward",
              "terminal": "the terminal flag", "episode": "the episode", "step": "the step"}
MAX_SHOWN = 12


@dataclass(frozen=True)
class ColumnLayout:
    """Which columns of a table hold the states, actions, next states, reward and flags.

    Attributes:
        states: the state columns. None: the ``state_<name>`` columns (the canonical layout).
        actions: the action columns. None: the ``action_<name>`` columns.
        next_states: the columns of the state after the step, one per state column and in the
            same order; needed exactly when ``states`` is given.
        reward: the reward column (of arriving in the next state). None: ``reward``.
        terminal: the column flagging absorbing next states (bool, 0/1, true/false). None:
            ``terminal`` if the table has it, else no state is absorbing.
        episode: the column numbering trajectories. None: ``episode`` if the table has it,
            else all rows are one recording.
        step: the column numbering time steps within an episode. None: ``step`` if the table
            has it, else the row order.

    State and action names default to the selected column names; ``state_names`` and
    ``action_names`` of :meth:`Transitions.from_frame` rename them, in the order selected.
    """

    states: tuple[str, ...] | None = None
    actions: tuple[str, ...] | None = None
    next_states: tuple[str, ...] | None = None
    reward: str | None = None
    terminal: str | None = None
    episode: str | None = None
    step: str | None = None

    def __post_init__(self) -> None:
        for role in ("states", "actions", "next_states"):
            value = getattr(self, role)
            if value is not None:
                object.__setattr__(self, role, _column_names(role, value))
        for role in ("reward", "terminal", "episode", "step"):
            value = getattr(self, role)
            if value is not None and (not isinstance(value, str) or not value):
                raise TypeError(f"{_option(role)} must name one column, got {str(value)[:80]!r}.")
        if (self.states is None) != (self.next_states is None):
            given, missing = ("states", "next_states") if self.next_states is None else ("next_states", "states")
            raise ValueError(f"{_option(given)} needs {_option(missing)} too: one next-state column per state "
                             "column, in the same order.")

    @classmethod
    def of(cls, layout: ColumnLayout | Mapping[str, Any] | None) -> ColumnLayout | None:
        """``layout`` as a ColumnLayout (a mapping gives its fields by name); None stays None."""
        if layout is None or isinstance(layout, ColumnLayout):
            return layout
        if not isinstance(layout, Mapping):
            raise TypeError(f"columns must be a ColumnLayout or a mapping of its fields, got {type(layout).__name__}.")
        return cls(**layout)


@dataclass(frozen=True)
class Selection:
    """A table in the canonical layout, its names, and the file column behind each canonical one."""

    frame: pd.DataFrame
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    labels: dict[str, str]


def select_columns(
    frame: pd.DataFrame,
    layout: ColumnLayout,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
) -> Selection:
    """The canonical table of the columns ``layout`` selects from ``frame``.

    Every cell is converted and checked here, so a message names the file's column and row.

    Raises:
        ValueError: a selected column is missing, present twice in the table or selected
            twice, non-numeric or non-finite; names and columns disagree in number; or more
            columns than :mod:`gprl.limits` allows.
    """
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(f"expected a pandas DataFrame, got {type(frame).__name__}.")
    present = [str(column) for column in frame.columns]
    roles, names_of_states, names_of_actions = _roles(layout, present, state_names, action_names)
    _check_selected(roles, present)
    validation.check_not_empty(frame)
    frame = frame.reset_index(drop=True)
    frame.columns = present
    states, actions, next_states = roles["states"], roles["actions"], roles["next_states"]
    canonical = dict(zip(validation.state_columns(names_of_states), states))
    canonical.update(zip(validation.action_columns(names_of_actions), actions))
    canonical[validation.REWARD] = roles["reward"][0]
    canonical.update(zip(validation.next_state_columns(names_of_states), next_states))
    columns: dict[str, np.ndarray] = {}
    for target, source in canonical.items():
        columns[target] = validation.to_float64(frame[source], source)
        validation.check_finite(columns[target], source)
    columns[validation.EPISODE] = (validation.to_int64(frame[roles["episode"][0]], roles["episode"][0])
                                   if roles["episode"] else np.zeros(len(frame), dtype=np.int64))
    columns[validation.STEP] = (validation.to_int64(frame[roles["step"][0]], roles["step"][0]) if roles["step"]
                                else _row_steps(columns[validation.EPISODE]))
    columns[validation.TERMINAL] = (validation.to_bool(frame[roles["terminal"][0]], roles["terminal"][0])
                                    if roles["terminal"] else np.zeros(len(frame), dtype=bool))
    for role, target in (("episode", validation.EPISODE), ("step", validation.STEP),
                         ("terminal", validation.TERMINAL)):
        if roles[role]:
            canonical[target] = roles[role][0]
    order = validation.expected_columns(names_of_states, names_of_actions)
    return Selection(pd.DataFrame({column: columns[column] for column in order}), names_of_states,
                     names_of_actions, canonical)


def _roles(
    layout: ColumnLayout, present: list[str], state_names: Sequence[str] | None, action_names: Sequence[str] | None
) -> tuple[dict[str, tuple[str, ...]], tuple[str, ...], tuple[str, ...]]:
    """The file columns of every role (the layout's, else the canonical names where present),
    and the state and action names: given, else the selected column names, else the
    ``state_<name>``/``action_<name>`` names."""
    if layout.states is not None:
        states, next_states = layout.states, layout.next_states
        check_limit("variables", len(states), f"the number of columns {_option('states')} selects")
        state_names = _names("state_names", state_names, states, "states")
    else:
        state_names = validation.check_names("state_names", state_names or _prefixed(present, "states"))
        states, next_states = validation.state_columns(state_names), validation.next_state_columns(state_names)
    if layout.actions is not None:
        actions = layout.actions
        check_limit("actions", len(actions), f"the number of columns {_option('actions')} selects")
        action_names = _names("action_names", action_names, actions, "actions")
    else:
        action_names = validation.check_names("action_names", action_names or _prefixed(present, "actions"))
        actions = validation.action_columns(action_names)
    check_limit("variables", len(states), "the number of state variables")
    check_limit("actions", len(actions), "the number of actions")
    if len(next_states) != len(states):
        raise ValueError(f"{_option('next_states')} selects {len(next_states)} column(s) but {_option('states')} "
                         f"selects {len(states)}: give one next-state column per state column, in the same order.")
    roles = {"states": tuple(states), "actions": tuple(actions), "next_states": tuple(next_states),
             "reward": (layout.reward or validation.REWARD,)}
    for role in ("terminal", "episode", "step"):
        chosen = getattr(layout, role)
        default = getattr(validation, role.upper())
        roles[role] = (chosen,) if chosen is not None else (default,) if default in present else ()
    return roles, state_names, action_names


def _prefixed(present: list[str], role: str) -> tuple[str, ...]:
    """Names of the canonical ``state_<name>``/``action_<name>`` columns, for a role not selected."""
    prefix = validation.STATE_PREFIX if role == "states" else validation.ACTION_PREFIX
    names = tuple(column[len(prefix):] for column in present if column.startswith(prefix) and len(column) > len(prefix))
    if not names:
        raise ValueError(f"the table has no {prefix}<name> columns, so {_option(role)} must select the "
                         f"{role[:-1]} columns. Its columns: {_shown(present)}.")
    return names


def _check_selected(roles: Mapping[str, tuple[str, ...]], present: list[str]) -> None:
    """Each selected column exists once in the table and serves one role."""
    seen: dict[str, str] = {}
    for role, columns in roles.items():
        for column in columns:
            if column in seen:
                where = (f"twice by {_option(role)}" if seen[column] == role
                         else f"as {ROLE_WORDS[seen[column]]} by {_option(seen[column])} and as {ROLE_WORDS[role]} by "
                              f"{_option(role)}")
                raise ValueError(f"column {column!r} is selected {where}; each selected column must be a "
                                 "different column of the table.")
            seen[column] = role
    counts = Counter(present)
    for role, columns in roles.items():
        for column in columns:
            count = counts[column]
            if count == 0:
                raise ValueError(f"the table has no column {column!r} (selected as {ROLE_WORDS[role]} by "
                                 f"{_option(role)}).{_suggestion(column, present)} Its columns: {_shown(present)}.")
            if count > 1:
                raise ValueError(f"the table has {count} columns named {column!r} (selected as {ROLE_WORDS[role]} by "
                                 f"{_option(role)}); "
                                 "rename them so that each name is unique.")


def _names(kind: str, given: Sequence[str] | None, columns: tuple[str, ...], role: str) -> tuple[str, ...]:
    """Variable names: ``given`` (one per selected column), else the selected column names."""
    if given is None:
        return validation.check_names(kind, columns)
    names = validation.check_names(kind, given)
    if len(names) != len(columns):
        raise ValueError(f"--{kind.replace('_', '-')} ({kind}=) gives {len(names)} name(s) ({', '.join(names[:8])}) "
                         f"but {_option(role)} selects {len(columns)} column(s) ({', '.join(columns[:8])}); give one "
                         "name per column, in order.")
    return names


def _row_steps(episodes: np.ndarray) -> np.ndarray:
    """0, 1, 2, ... within each run of equal episode ids: the row order as time steps."""
    index = np.arange(len(episodes))
    starts = np.r_[True, episodes[1:] != episodes[:-1]]
    return (index - np.maximum.accumulate(np.where(starts, index, 0))).astype(np.int64)


def _column_names(role: str, value: object) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise TypeError(f"{_option(role)} must be a sequence of column names, got {str(value)[:80]!r}.")
    names = tuple(value)
    if not names:
        raise ValueError(f"{_option(role)} must select at least one column, got none.")
    if not all(isinstance(name, str) and name for name in names):
        raise TypeError(f"{_option(role)} must be non-empty column names, got {str(names)[:80]}.")
    return names


def _option(role: str) -> str:
    """How to set a role: the command-line option, then the ColumnLayout field."""
    field, flag = OPTIONS[role]
    return f"{flag} ({field}=)"


def _shown(columns: list[str]) -> str:
    shown = ", ".join(columns[:MAX_SHOWN])
    return shown + (f", ... ({len(columns)} in all)" if len(columns) > MAX_SHOWN else "")


def _suggestion(column: str, present: list[str]) -> str:
    close = difflib.get_close_matches(column, present[:1000], n=2, cutoff=0.6)
    return f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
