"""Transitions: the immutable, validated batch of data that GPRL learns from.

GPRL never touches the real system during policy search: it learns a world model from a
fixed batch of transitions and searches in that model. :class:`Transitions` is that batch;
:mod:`gprl.data.collect` makes one from an env, :mod:`gprl.data.io` keeps it in files and
:mod:`gprl.data.validation` checks every table it is built from.

Schema
------
``Transitions.frame`` is a :class:`pandas.DataFrame` with exactly these columns, in order,
and a default ``0..n-1`` index (error messages call positions "rows"):

==========================  =========  ===================================================
column                      dtype      meaning
==========================  =========  ===================================================
``episode``                 int64      trajectory id; the rows of an episode are contiguous
``step``                    int64      time step, strictly increasing within an episode
``state_<s>``               float64    one column per state name ``s``, state before the step
``action_<a>``              float64    one column per action name ``a``
``reward``                  float64    reward of the transition (of arriving in next state)
``next_state_<s>``          float64    state after the step
``terminal``                bool       whether the next state is absorbing (goal, failure)
==========================  =========  ===================================================

Within an episode, a row's next state equals the following row's state whenever the
following row's step is one larger (relative tolerance 1e-9). All floats are finite.

Metadata travels with the table: ``state_names``, ``action_names``, action bounds
``action_low``/``action_high``, the gymnasium ``benchmark`` id, ``env_kwargs`` (constructor
arguments of the physics or env, so a model or evaluation can rebuild it) and ``history``
(the observation-window length that models and policies use; 0 for Markov data, 30 for the
Industrial Benchmark). Parquet files keep the metadata as JSON in the schema metadata under
the key ``gprl``; CSV files keep it in a sidecar ``<file>.meta.json`` (:mod:`gprl.data.io`).
The ``benchmark`` is only a name here: what it means is asked of
:func:`gprl.envs.registry.get_benchmark` by whoever needs it, and nothing a file names is
ever imported.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gprl.data import io as data_io
from gprl.data import validation
from gprl.data.benchmark_check import known_entry, match_benchmark
from gprl.data.columns import ColumnLayout, select_columns
from gprl.limits import check_limit


@dataclasses.dataclass(frozen=True, eq=False)
class Transitions:
    """An immutable, validated batch of transitions; see the module docstring for the schema.

    Build one with :func:`~gprl.data.collect.collect_transitions`, :meth:`from_frame` or
    :meth:`load`; the constructor itself only accepts a table that already has the
    canonical columns and dtypes, and checks it.
    """

    frame: pd.DataFrame
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    benchmark: str | None = None
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    history: int = 0

    def __post_init__(self) -> None:
        state_names = validation.check_names("state_names", self.state_names)
        action_names = validation.check_names("action_names", self.action_names)
        low, high = validation.check_bounds(self.action_low, self.action_high, action_names)
        if self.benchmark is not None and not isinstance(self.benchmark, str):
            raise TypeError(
                f"benchmark must be a gymnasium id string or None, got {self.benchmark!r}."
            )
        if (
            isinstance(self.history, bool)
            or not isinstance(self.history, (int, np.integer))
            or self.history < 0
        ):
            raise ValueError(f"history must be a non-negative integer, got {self.history!r}.")
        validation.validate_frame(self.frame, state_names, action_names)
        # Under pandas copy-on-write a shallow copy is free and detaches the caller's later edits.
        object.__setattr__(self, "frame", self.frame.copy(deep=False))
        object.__setattr__(self, "state_names", state_names)
        object.__setattr__(self, "action_names", action_names)
        object.__setattr__(self, "action_low", low)
        object.__setattr__(self, "action_high", high)
        object.__setattr__(self, "env_kwargs", validation.json_normalised(self.env_kwargs))
        object.__setattr__(self, "history", int(self.history))
        _check_env_kwargs(self.benchmark, self.env_kwargs)

    @classmethod
    def from_frame(
        cls,
        frame: pd.DataFrame,
        *,
        columns: ColumnLayout | Mapping[str, Any] | None = None,
        state_names: Sequence[str] | None = None,
        action_names: Sequence[str] | None = None,
        action_low: Sequence[float] | None = None,
        action_high: Sequence[float] | None = None,
        benchmark: str | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
        history: int | None = None,
    ) -> Transitions:
        """Validate and convert a table with the schema's columns (in any order), or any
        table whose columns ``columns`` selects (:class:`~gprl.data.columns.ColumnLayout`).

        Names default to those of the ``state_*`` and ``action_*`` columns (or of the selected
        columns). A ``benchmark`` this process knows is checked: the data must have its state
        and action names (they are put in its order), and it supplies the action bounds and
        ``history`` not given. Otherwise action bounds default to the data's range, with a
        warning, because the true bounds matter for policy search and cannot be known from
        samples; ``history`` defaults to 0.
        """
        layout = ColumnLayout.of(columns)
        labels: dict[str, str] | None = None
        if layout is not None:
            selection = select_columns(frame, layout, state_names, action_names)
            canonical, state_names, action_names = selection.frame, selection.state_names, selection.action_names
            labels = selection.labels
        else:
            if state_names is None or action_names is None:
                inferred_states, inferred_actions = validation.infer_names(frame.columns)
                state_names = inferred_states if state_names is None else state_names
                action_names = inferred_actions if action_names is None else action_names
            state_names = validation.check_names("state_names", state_names)
            action_names = validation.check_names("action_names", action_names)
            check_limit("variables", len(state_names), "the number of state variables")
            check_limit("actions", len(action_names), "the number of actions")
            canonical = validation.coerce_frame(frame, state_names, action_names)
        entry = known_entry(benchmark)
        if entry is not None:
            match = match_benchmark(entry, state_names, action_names)
            state_names, action_names, benchmark = match.state_names, match.action_names, match.benchmark
            canonical = canonical[validation.expected_columns(state_names, action_names)]
            action_low = match.action_low if action_low is None else action_low
            action_high = match.action_high if action_high is None else action_high
            history = match.history if history is None else history
        if action_low is None or action_high is None:
            action_low, action_high = _bounds_from_data(canonical, action_names, action_low, action_high, labels)
        if labels is not None:  # checked here too, so that a broken chain names the file's columns
            validation.validate_frame(canonical, state_names, action_names, labels)
        return cls(
            frame=canonical,
            state_names=state_names,
            action_names=action_names,
            action_low=tuple(action_low),
            action_high=tuple(action_high),
            benchmark=benchmark,
            env_kwargs=dict(env_kwargs or {}),
            history=0 if history is None else history,
        )

    # ----------------------------------------------------------------- accessors
    def __len__(self) -> int:
        return len(self.frame)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Transitions):
            return NotImplemented
        return self.metadata() == other.metadata() and self.frame.equals(other.frame)

    __hash__ = None  # type: ignore[assignment]  # holds a mutable DataFrame

    def __repr__(self) -> str:
        return (
            f"Transitions(benchmark={self.benchmark!r}, n_transitions={len(self)}, "
            f"n_episodes={self.n_episodes}, state_names={self.state_names}, "
            f"action_names={self.action_names}, history={self.history})"
        )

    def _columns(self, columns: list[str]) -> np.ndarray:
        return self.frame[columns].to_numpy(dtype=np.float64, copy=True)

    @property
    def states(self) -> np.ndarray:
        """States before each step, float64 ``(n, n_states)``."""
        return self._columns(validation.state_columns(self.state_names))

    @property
    def actions(self) -> np.ndarray:
        """Actions, float64 ``(n, n_actions)``."""
        return self._columns(validation.action_columns(self.action_names))

    @property
    def rewards(self) -> np.ndarray:
        """Rewards, float64 ``(n,)``."""
        return self.frame[validation.REWARD].to_numpy(dtype=np.float64, copy=True)

    @property
    def next_states(self) -> np.ndarray:
        """States after each step, float64 ``(n, n_states)``."""
        return self._columns(validation.next_state_columns(self.state_names))

    @property
    def terminals(self) -> np.ndarray:
        """Whether each next state is absorbing, bool ``(n,)``."""
        return self.frame[validation.TERMINAL].to_numpy(dtype=bool, copy=True)

    @property
    def episodes(self) -> np.ndarray:
        """Episode id of each row, int64 ``(n,)``."""
        return self.frame[validation.EPISODE].to_numpy(dtype=np.int64, copy=True)

    @property
    def steps(self) -> np.ndarray:
        """Time step of each row, int64 ``(n,)``."""
        return self.frame[validation.STEP].to_numpy(dtype=np.int64, copy=True)

    @property
    def episode_ids(self) -> np.ndarray:
        """The distinct episode ids, in order of appearance."""
        return pd.unique(self.frame[validation.EPISODE]).astype(np.int64)

    @property
    def n_episodes(self) -> int:
        """Number of distinct episodes."""
        return int(self.frame[validation.EPISODE].nunique())

    @property
    def n_states(self) -> int:
        """Number of state variables."""
        return len(self.state_names)

    @property
    def n_actions(self) -> int:
        """Number of action variables."""
        return len(self.action_names)

    def state_mean(self) -> np.ndarray:
        """Mean of each state variable over all rows (for input normalisation)."""
        return self.states.mean(axis=0)

    def state_std(self) -> np.ndarray:
        """Population standard deviation of each state variable, 1 where it is constant.

        Constant variables (a fixed set point) would otherwise divide by zero when normalised.
        """
        std = self.states.std(axis=0)
        return np.where(std > 0, std, 1.0)

    def metadata(self) -> dict[str, Any]:
        """Everything but the table, as JSON-ready values (what ``save`` stores)."""
        return {
            "state_names": list(self.state_names),
            "action_names": list(self.action_names),
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
            "benchmark": self.benchmark,
            "env_kwargs": self.env_kwargs,
            "history": self.history,
        }

    # ------------------------------------------------------------ history windows
    def history_windows(self, history: int | None = None) -> np.ndarray:
        """Windows of past states ending at each row, float64 ``(n, history, n_states)``.

        Index 0 is the row's own state (lag 0) and index j the state j rows earlier in the
        same episode; lags before the episode's first row repeat its first state, so every
        row has a full window and no window mixes episodes.
        """
        history = self._resolve_history(history)
        return self.states[self.window_rows(np.arange(len(self)), history)]

    def next_history_windows(self, history: int | None = None) -> np.ndarray:
        """Windows ending at each row's next state, float64 ``(n, history, n_states)``.

        This is the row's history window shifted by one step with the next state at index 0:
        what a history world model should predict.
        """
        history = self._resolve_history(history)
        newest = self.next_states[:, None, :]
        if history == 1:
            return newest
        older = self.states[self.window_rows(np.arange(len(self)), history - 1)]
        return np.concatenate([newest, older], axis=1)

    def window_rows(self, rows: np.ndarray, history: int) -> np.ndarray:
        """Row indices of the windows ending at ``rows``, int ``(len(rows), history)``."""
        rows = np.asarray(rows, dtype=np.int64)
        episodes = self.frame[validation.EPISODE].to_numpy()
        is_start = np.r_[True, episodes[1:] != episodes[:-1]]
        index = np.arange(len(episodes))
        position = index - np.maximum.accumulate(np.where(is_start, index, 0))
        lags = np.arange(history)
        return rows[:, None] - np.minimum(lags[None, :], position[rows][:, None])

    def _resolve_history(self, history: int | None) -> int:
        history = self.history if history is None else history
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or history < 1:
            raise ValueError(
                f"history must be a positive number of steps, got {history!r} (this data set "
                f"has history={self.history}); pass history=... explicitly for Markov data."
            )
        return int(history)

    # ------------------------------------------------------------ subsets, splits
    def subset(self, episode_ids: Iterable[int]) -> Transitions:
        """The rows of the given episodes, in their original order, with the same metadata."""
        wanted = np.unique(np.asarray(list(episode_ids), dtype=np.int64))
        unknown = np.setdiff1d(wanted, self.episode_ids)
        if unknown.size:
            raise ValueError(
                f"episode ids {unknown.tolist()} are not in this data set; it has episodes "
                f"{validation.abbreviate(self.episode_ids.tolist())}."
            )
        if wanted.size == 0:
            raise ValueError("subset needs at least one episode id, got none.")
        mask = self.frame[validation.EPISODE].isin(wanted).to_numpy()
        return dataclasses.replace(self, frame=self.frame.loc[mask].reset_index(drop=True))

    def split(
        self, fractions: Sequence[float] = (0.8, 0.1, 0.1), seed: int | None = 0
    ) -> tuple[Transitions, ...]:
        """Split by whole episodes into sets of about the given fractions of the episodes.

        The paper splits into training, validation and generalisation sets (80/10/10) by
        whole trajectories so that no trajectory leaks from training into the test sets.
        Every set gets at least one episode.

        Raises:
            ValueError: a fraction is not positive, they do not sum to 1, or there are fewer
                episodes than sets.
        """
        counts = validation.split_counts(fractions, self.n_episodes)
        shuffled = np.random.default_rng(seed).permutation(self.episode_ids)
        bounds = np.cumsum([0, *counts])
        return tuple(
            self.subset(shuffled[start:stop]) for start, stop in zip(bounds[:-1], bounds[1:])
        )

    # --------------------------------------------------------------------- files
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write to ``.csv`` (plus a ``.meta.json`` sidecar) or ``.parquet``, atomically."""
        return data_io.save_transitions(self, path)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        *,
        state_names: Sequence[str] | None = None,
        action_names: Sequence[str] | None = None,
        action_low: Sequence[float] | None = None,
        action_high: Sequence[float] | None = None,
        benchmark: str | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
        history: int | None = None,
        columns: ColumnLayout | Mapping[str, Any] | None = None,
    ) -> Transitions:
        """Read a ``.csv`` or ``.parquet`` file and validate it.

        Stored metadata (Parquet schema metadata or the CSV sidecar) is used where present;
        keyword arguments override it, and supply it for files written by other tools. Without
        either, names come from the ``state_*``/``action_*`` columns (or the columns that
        ``columns`` selects) and action bounds from the benchmark or the data (with a warning).

        Raises:
            ValueError: unsupported suffix, empty file, a benchmark other than the one the file
                stores, or a table that fails validation (the message names the file, the
                column and the row).
        """
        frame, stored = data_io.read_table(path)
        _check_same_benchmark(path, stored.get("benchmark"), benchmark)
        overrides = {
            "state_names": state_names,
            "action_names": action_names,
            "action_low": action_low,
            "action_high": action_high,
            "benchmark": benchmark,
            "env_kwargs": env_kwargs,
            "history": history,
        }
        try:
            return cls.from_frame(frame, columns=columns, **data_io.merged_metadata(stored, overrides))
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from error


def _bounds_from_data(
    frame: pd.DataFrame,
    action_names: Sequence[str],
    low: Sequence[float] | None,
    high: Sequence[float] | None,
    labels: Mapping[str, str] | None,
) -> tuple[Sequence[float], Sequence[float]]:
    """Action bounds not given: the data's range, with a warning that they should be given."""
    columns = validation.action_columns(action_names)
    for column in columns:
        validation.check_finite(frame[column].to_numpy(), (labels or {}).get(column, column))
    actions = frame[columns].to_numpy()
    warnings.warn(
        "action bounds were not given, so they are taken from the data's range "
        f"(low={actions.min(axis=0).tolist()}, high={actions.max(axis=0).tolist()}); "
        "pass action_low=... and action_high=... (--action-low and --action-high on the command "
        "line) to set the true bounds.",
        stacklevel=3,
    )
    return (actions.min(axis=0).tolist() if low is None else low,
            actions.max(axis=0).tolist() if high is None else high)


def _check_env_kwargs(benchmark: str | None, env_kwargs: Mapping[str, Any]) -> None:
    """Build the benchmark's physics from the stored constructor arguments once, so that a file
    asking for 10^7 substeps or a horizon of 10^9 is refused when it is read, not mid-fit."""
    entry = known_entry(benchmark)
    if entry is None or entry.physics is None or not env_kwargs:
        return
    try:
        entry.make_physics(**env_kwargs)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"env_kwargs: {error}") from None


def _check_same_benchmark(path: str | os.PathLike[str], stored: object, given: str | None) -> None:
    """Refuse data a file says are one benchmark's but the caller says are another's."""
    if given is None or stored is None:
        return
    stored_entry, given_entry = known_entry(stored), known_entry(given)
    stored_id = stored_entry.id if stored_entry else stored
    given_id = given_entry.id if given_entry else given
    if stored_id != given_id:
        raise ValueError(
            f"{path}: its metadata says it holds {str(stored_id)[:80]} data, but {given_id} was asked for; use "
            f"data of {given_id}, or leave the benchmark out to keep the file's."
        )
