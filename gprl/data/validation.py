"""Checks that a transitions table is well formed, with errors that point at the bad cell.

Batch data comes from files that people edit, concatenate and export from other tools, so
every check names the column and the row (0-based position in the table, header not
counted) that broke it, and says what was expected.
:class:`~gprl.data.transitions.Transitions` calls :func:`coerce_frame` on tables it is
handed (``Transitions.from_frame`` and ``load``) and :func:`validate_frame` on every
``Transitions`` it builds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

EPISODE = "episode"
STEP = "step"
REWARD = "reward"
TERMINAL = "terminal"
STATE_PREFIX = "state_"
ACTION_PREFIX = "action_"
NEXT_STATE_PREFIX = "next_state_"

FORMAT_NAME = "gprl-transitions"
FORMAT_VERSION = 1
METADATA_KEYS = (
    "state_names",
    "action_names",
    "action_low",
    "action_high",
    "benchmark",
    "env_kwargs",
    "history",
)
CHAIN_RELATIVE_TOLERANCE = (
    1e-9  # CSV round trips are exact; this only absorbs other tools' rounding
)

_TRUE_STRINGS = frozenset({"true", "1", "1.0"})
_FALSE_STRINGS = frozenset({"false", "0", "0.0"})


def state_columns(state_names: Sequence[str]) -> list[str]:
    """Column names of the states, ``state_<name>``."""
    return [STATE_PREFIX + name for name in state_names]


def action_columns(action_names: Sequence[str]) -> list[str]:
    """Column names of the actions, ``action_<name>``."""
    return [ACTION_PREFIX + name for name in action_names]


def next_state_columns(state_names: Sequence[str]) -> list[str]:
    """Column names of the successor states, ``next_state_<name>``."""
    return [NEXT_STATE_PREFIX + name for name in state_names]


def expected_columns(state_names: Sequence[str], action_names: Sequence[str]) -> list[str]:
    """All columns of a transitions table, in their canonical order."""
    return [
        EPISODE,
        STEP,
        *state_columns(state_names),
        *action_columns(action_names),
        REWARD,
        *next_state_columns(state_names),
        TERMINAL,
    ]


def float_columns(state_names: Sequence[str], action_names: Sequence[str]) -> list[str]:
    """The float64 columns: states, actions, reward and next states."""
    return [
        *state_columns(state_names),
        *action_columns(action_names),
        REWARD,
        *next_state_columns(state_names),
    ]


def infer_names(columns: Iterable[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Read state and action names off ``state_*`` and ``action_*`` columns, in column order."""
    columns = [str(column) for column in columns]
    state_names = tuple(
        column[len(STATE_PREFIX) :] for column in columns if column.startswith(STATE_PREFIX)
    )
    action_names = tuple(
        column[len(ACTION_PREFIX) :] for column in columns if column.startswith(ACTION_PREFIX)
    )
    if not state_names or not action_names:
        shown = ", ".join(columns[:8]) + (f", ... ({len(columns)} in all)" if len(columns) > 8 else "")
        raise ValueError(
            "no 'state_<name>' and 'action_<name>' columns tell the states and actions apart; "
            "select them with --states, --actions, --next-states and --reward-column "
            f"(columns=ColumnLayout(...) in Python; docs/own-data.md). Columns: {shown}."
        )
    return state_names, action_names


def check_names(kind: str, names: object) -> tuple[str, ...]:
    """Return ``names`` as a tuple of unique non-empty strings, or raise naming the problem."""
    if isinstance(names, str) or not isinstance(names, Iterable):
        raise TypeError(f"{kind} must be a sequence of strings, got {names!r}.")
    names = tuple(names)
    if not names:
        raise ValueError(f"{kind} must name at least one variable, got an empty sequence.")
    for name in names:
        if not isinstance(name, str) or not name:
            raise TypeError(f"{kind} must be non-empty strings, got {name!r} in {names!r}.")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"{kind} must be unique, got {duplicates} more than once in {names!r}.")
    return names


def check_columns(
    columns: Iterable[object], state_names: Sequence[str], action_names: Sequence[str]
) -> None:
    """Raise when columns are missing or unexpected, listing both and the expected set."""
    present = [str(column) for column in columns]
    expected = expected_columns(state_names, action_names)
    duplicates = sorted({column for column in present if present.count(column) > 1})
    if duplicates:
        raise ValueError(f"transitions table has duplicate columns {duplicates}.")
    missing = [column for column in expected if column not in present]
    extra = [column for column in present if column not in expected]
    if missing or extra:
        problems = []
        if missing:
            problems.append(f"is missing columns {missing}")
        if extra:
            problems.append(f"has unexpected columns {extra}")
        raise ValueError(
            f"transitions table {' and '.join(problems)}; expected exactly {expected} "
            f"(state names {list(state_names)}, action names {list(action_names)}). "
            f"Rename or drop columns, or pass the right state_names/action_names."
        )


def coerce_frame(
    frame: pd.DataFrame, state_names: Sequence[str], action_names: Sequence[str]
) -> pd.DataFrame:
    """Return a copy of ``frame`` with canonical column order, a fresh index and exact dtypes.

    Raises:
        ValueError: a column is missing or unexpected, or a cell cannot be converted (the
            message names the column and the row).
    """
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(f"expected a pandas DataFrame, got {type(frame).__name__}.")
    check_columns(frame.columns, state_names, action_names)
    check_not_empty(frame)
    frame = frame.reset_index(drop=True)
    frame.columns = [str(column) for column in frame.columns]
    columns: dict[str, np.ndarray] = {
        EPISODE: to_int64(frame[EPISODE], EPISODE),
        STEP: to_int64(frame[STEP], STEP),
    }
    for column in float_columns(state_names, action_names):
        columns[column] = to_float64(frame[column], column)
    columns[TERMINAL] = to_bool(frame[TERMINAL])
    return pd.DataFrame(
        {column: columns[column] for column in expected_columns(state_names, action_names)}
    )


def check_not_empty(frame: pd.DataFrame) -> None:
    """Raise when the table has no rows: nothing can be learned from it."""
    if len(frame) == 0:
        raise ValueError(
            "transitions table has no rows; collect data with gprl.collect_transitions(...) "
            "or check that the file holds data below its header."
        )


def validate_frame(
    frame: pd.DataFrame,
    state_names: Sequence[str],
    action_names: Sequence[str],
    labels: Mapping[str, str] | None = None,
) -> None:
    """Check a canonical table: columns, dtypes, finiteness, episode structure, chaining.

    ``labels`` maps canonical column names to the names the user's file gives them
    (:mod:`gprl.data.columns`), so that a message names the column the user can find.

    Raises:
        ValueError: the first problem found, naming the column and the row.
    """
    labels = labels or {}
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(f"frame must be a pandas DataFrame, got {type(frame).__name__}.")
    check_columns(frame.columns, state_names, action_names)
    expected = expected_columns(state_names, action_names)
    if list(frame.columns) != expected:
        raise ValueError(
            f"transitions columns are out of order: got {list(frame.columns)}, expected "
            f"{expected}; build the table with Transitions.from_frame(...), which reorders them."
        )
    check_not_empty(frame)
    if (
        not isinstance(frame.index, pd.RangeIndex)
        or frame.index.start != 0
        or frame.index.step != 1
    ):
        raise ValueError(
            "transitions table must have a default 0..n-1 index so that row numbers are "
            "positions; use Transitions.from_frame(...) or frame.reset_index(drop=True)."
        )
    _check_dtypes(frame, state_names, action_names)
    for column in float_columns(state_names, action_names):
        check_finite(frame[column].to_numpy(), labels.get(column, column))
    episodes = frame[EPISODE].to_numpy()
    steps = frame[STEP].to_numpy()
    # A table from another tool without an episode column is one recording: say how to split it.
    split = ("" if not labels or EPISODE in labels else
             "; if the rows are several recordings, select the column that numbers them (--episode-column, "
             "episode= in the ColumnLayout)")
    _check_episodes_contiguous(episodes, labels.get(EPISODE, EPISODE))
    _check_steps_increase(episodes, steps, labels.get(STEP, STEP), split)
    _check_chaining(frame, episodes, steps, state_names, labels, split)


def _check_dtypes(
    frame: pd.DataFrame, state_names: Sequence[str], action_names: Sequence[str]
) -> None:
    wanted = {EPISODE: np.dtype(np.int64), STEP: np.dtype(np.int64), TERMINAL: np.dtype(bool)}
    wanted.update(
        {column: np.dtype(np.float64) for column in float_columns(state_names, action_names)}
    )
    for column, dtype in wanted.items():
        if frame[column].dtype != dtype:
            raise ValueError(
                f"column {column!r} must have dtype {dtype}, got {frame[column].dtype}; "
                f"Transitions.from_frame(...) converts compatible columns."
            )


def show(value: object) -> str:
    """``repr`` of a cell, with numpy scalars shown as plain Python numbers."""
    return repr(value.item() if isinstance(value, np.generic) else value)


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def to_float64(series: pd.Series, column: str) -> np.ndarray:
    """``series`` as float64; a non-numeric cell is refused naming ``column`` and its row."""
    if pd.api.types.is_numeric_dtype(series.dtype):
        return series.to_numpy(dtype=np.float64, na_value=np.nan)
    converted = pd.to_numeric(series, errors="coerce")
    unparsable = (converted.isna() & series.notna()).to_numpy()
    if unparsable.any():
        row = _first(unparsable)
        raise ValueError(
            f"column {column!r} must be numeric, but row {row} holds {show(series.iloc[row])} "
            f"(column dtype {series.dtype}); fix or drop that row."
        )
    return converted.to_numpy(dtype=np.float64, na_value=np.nan)


def to_int64(series: pd.Series, column: str) -> np.ndarray:
    """``series`` as int64; a cell that is not an integer is refused naming ``column`` and its row."""
    if pd.api.types.is_integer_dtype(series.dtype) and not series.isna().any():
        return series.to_numpy(dtype=np.int64)
    values = to_float64(series, column)
    not_integral = ~np.isfinite(values) | (values != np.round(values))
    if not_integral.any():
        row = _first(not_integral)
        raise ValueError(
            f"column {column!r} must hold integers, but row {row} holds {show(series.iloc[row])}."
        )
    return values.astype(np.int64)


def to_bool(series: pd.Series, column: str = TERMINAL) -> np.ndarray:
    """``series`` as bool (bool, 0/1 or true/false strings), else refused naming the row."""
    if pd.api.types.is_bool_dtype(series.dtype) and not series.isna().any():
        return series.to_numpy(dtype=bool)
    if pd.api.types.is_numeric_dtype(series.dtype):
        values = series.to_numpy(dtype=np.float64, na_value=np.nan)
        invalid = ~np.isin(values, (0.0, 1.0))
        if not invalid.any():
            return values == 1.0
    else:
        text = series.astype("string").str.strip().str.lower()
        is_true = text.isin(_TRUE_STRINGS).to_numpy(dtype=bool, na_value=False)
        is_false = text.isin(_FALSE_STRINGS).to_numpy(dtype=bool, na_value=False)
        invalid = ~(is_true | is_false)
        if not invalid.any():
            return is_true
    row = _first(invalid)
    raise ValueError(
        f"column {column!r} must be bool or 0/1, but row {row} holds {show(series.iloc[row])} "
        f"(column dtype {series.dtype})."
    )


def check_finite(values: np.ndarray, column: str) -> None:
    """Refuse a NaN or infinity, naming ``column`` and the first row that holds one."""
    bad = ~np.isfinite(values)
    if bad.any():
        row = _first(bad)
        raise ValueError(
            f"column {column!r} has a missing or non-finite value ({values[row]}) in row {row}; "
            f"every state, action and reward must be finite: drop or repair that row."
        )


def _check_episodes_contiguous(episodes: np.ndarray, label: str) -> None:
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    run_episodes = episodes[starts]
    if len(np.unique(run_episodes)) == len(run_episodes):
        return
    seen: dict[int, int] = {}
    for start, episode in zip(starts, run_episodes):
        if episode in seen:
            raise ValueError(
                f"column {label!r}: the rows of episode {int(episode)} are not contiguous "
                f"(row {seen[episode]} and row {int(start)} are separated by other episodes); "
                f"sort the table, e.g. frame.sort_values([{label!r}, 'step'], kind='stable')."
            )
        seen[episode] = int(start)


def _check_steps_increase(episodes: np.ndarray, steps: np.ndarray, label: str, split: str) -> None:
    same_episode = episodes[1:] == episodes[:-1]
    bad = same_episode & (steps[1:] <= steps[:-1])
    if bad.any():
        row = _first(bad)
        raise ValueError(
            f"column {label!r} must increase within an episode, but in episode "
            f"{int(episodes[row])} row {row + 1} has step {int(steps[row + 1])} after step "
            f"{int(steps[row])} in row {row}; sort the table by episode and step or fix the steps{split}."
        )


def _check_chaining(
    frame: pd.DataFrame,
    episodes: np.ndarray,
    steps: np.ndarray,
    state_names: Sequence[str],
    labels: Mapping[str, str],
    split: str,
) -> None:
    if len(frame) < 2:
        return
    consecutive = (episodes[1:] == episodes[:-1]) & (steps[1:] == steps[:-1] + 1)
    next_states = frame[next_state_columns(state_names)].to_numpy()[:-1]
    following_states = frame[state_columns(state_names)].to_numpy()[1:]
    scale = np.maximum(1.0, np.maximum(np.abs(next_states), np.abs(following_states)))
    mismatch = np.abs(next_states - following_states) > CHAIN_RELATIVE_TOLERANCE * scale
    mismatch &= consecutive[:, None]
    if not mismatch.any():
        return
    row, variable = np.argwhere(mismatch)[0]
    name = state_names[variable]
    next_column = labels.get(NEXT_STATE_PREFIX + name, NEXT_STATE_PREFIX + name)
    column = labels.get(STATE_PREFIX + name, STATE_PREFIX + name)
    raise ValueError(
        f"next states do not chain in episode {int(episodes[row])}: column "
        f"{next_column!r} of row {row} is {show(next_states[row, variable])}, but column "
        f"{column!r} of row {row + 1} (step {int(steps[row + 1])}, the next step) is "
        f"{show(following_states[row, variable])}; within an episode each row's next state must be "
        f"the following row's state. Fix the rows or give the rows after a break a new episode id{split}."
    )


# ---------------------------------------------------------------- metadata
def check_bounds(
    low: Sequence[float], high: Sequence[float], action_names: Sequence[str]
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    low_array = np.asarray(low, dtype=np.float64).reshape(-1)
    high_array = np.asarray(high, dtype=np.float64).reshape(-1)
    if low_array.size != len(action_names) or high_array.size != len(action_names):
        raise ValueError(
            f"action_low and action_high (--action-low, --action-high) need one value per action "
            f"{list(action_names)}, got {low_array.tolist()} and {high_array.tolist()}."
        )
    if (
        not (np.isfinite(low_array).all() and np.isfinite(high_array).all())
        or (low_array > high_array).any()
    ):
        raise ValueError(
            f"action bounds must be finite with low <= high, got low={low_array.tolist()}, "
            f"high={high_array.tolist()}."
        )
    return tuple(low_array.tolist()), tuple(high_array.tolist())


def json_normalised(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Return a JSON round-tripped copy, so that saved and loaded data compare equal.

    Tuples become lists here rather than on the way back from a file.
    """
    if not isinstance(env_kwargs, Mapping):
        raise TypeError(
            f"env_kwargs must be a mapping of constructor arguments, got {env_kwargs!r}."
        )
    for key, value in env_kwargs.items():
        try:
            json.dumps(value)
        except (TypeError, ValueError) as error:
            raise TypeError(
                f"env_kwargs[{key!r}] = {value!r} cannot be stored as JSON; store plain numbers, "
                f"strings, lists or dicts."
            ) from error
    return json.loads(json.dumps(dict(env_kwargs)))


def abbreviate(values: list[int], limit: int = 10) -> str:
    shown = ", ".join(str(value) for value in values[:limit])
    return f"[{shown}{', ...' if len(values) > limit else ''}] ({len(values)} in all)"


def split_counts(fractions: Sequence[float], n_episodes: int) -> list[int]:
    """Episodes per set: largest-remainder rounding, then at least one per set."""
    fractions = [float(fraction) for fraction in fractions]
    if len(fractions) < 2:
        raise ValueError(f"fractions must name at least two sets, got {fractions}.")
    if any(not math.isfinite(fraction) or fraction <= 0 for fraction in fractions):
        raise ValueError(f"every fraction must be positive, got {fractions}.")
    if abs(sum(fractions) - 1.0) > 1e-9:
        raise ValueError(f"fractions must sum to 1, got {fractions} (sum {sum(fractions)}).")
    if n_episodes < len(fractions):
        raise ValueError(
            f"cannot split {n_episodes} episode(s) into {len(fractions)} non-empty sets; "
            f"collect more episodes or use fewer fractions."
        )
    exact = [fraction * n_episodes for fraction in fractions]
    counts = [math.floor(value) for value in exact]
    by_remainder = sorted(range(len(exact)), key=lambda index: counts[index] - exact[index])
    for index in by_remainder[: n_episodes - sum(counts)]:
        counts[index] += 1
    for index, count in enumerate(counts):
        if count == 0:
            counts[index] = 1
            counts[counts.index(max(counts))] -= 1
    return counts


def parse_metadata(text: str, source: Path) -> dict[str, Any]:
    try:
        metadata = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"metadata in {source} is not valid JSON: {error}") from error
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT_NAME:
        raise ValueError(
            f"metadata in {source} is not gprl transitions metadata (no format {FORMAT_NAME!r})."
        )
    version = metadata.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(
            f"metadata in {source} has format_version {str(version)[:40]!r}; expected a positive "
            f"integer (this gprl writes {FORMAT_VERSION})."
        )
    if version > FORMAT_VERSION:
        raise ValueError(
            f"metadata in {source} was written by a newer gprl (transitions format_version "
            f"{version}; this gprl reads up to {FORMAT_VERSION}); upgrade gprl to read it."
        )
    keys = METADATA_KEYS
    missing = [key for key in keys if key not in metadata]
    if missing:
        raise ValueError(f"metadata in {source} lacks the keys {missing}.")
    return {key: metadata[key] for key in keys}
