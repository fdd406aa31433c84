"""What each generation did: the record handed to callbacks, its checkpoint form, the history tables."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

__all__ = ["Callback", "GenerationRecord", "histories", "record_from_state", "record_state"]


@dataclass(frozen=True)
class GenerationRecord:
    """What one generation did; handed to callbacks and collected in ``history_``."""

    generation: int
    best_fitness: float
    best_complexity: float
    mean_fitness: float
    median_fitness: float
    n_invalid: int
    front_size: int
    n_evaluations: int
    n_cache_hits: int
    seconds: float
    best_per_complexity: dict[float, float] = field(repr=False)


#: Called with each generation's record; returning True stops the run.
Callback = Callable[[GenerationRecord], bool | None]


def histories(records: Sequence[GenerationRecord]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per generation, and the best fitness per complexity per generation."""
    history = pd.DataFrame(
        [{key: value for key, value in vars(record).items() if key != "best_per_complexity"} for record in records]
    )
    front_history = pd.DataFrame(
        [
            {"generation": record.generation, "complexity": complexity, "best_fitness": fitness}
            for record in records
            for complexity, fitness in sorted(record.best_per_complexity.items())
        ]
    )
    return history, front_history


def record_state(record: GenerationRecord) -> dict[str, Any]:
    """A record as JSON values (a checkpoint keeps them all, so a resumed history is whole)."""
    state = {key: value for key, value in vars(record).items() if key != "best_per_complexity"}
    # JSON objects have string keys; pairs keep the float complexities exact.
    state["best_per_complexity"] = [[c, f] for c, f in record.best_per_complexity.items()]
    return state


def record_from_state(state: Mapping[str, Any]) -> GenerationRecord:
    """The record written by :func:`record_state`."""
    values = dict(state)
    values["best_per_complexity"] = {c: f for c, f in values["best_per_complexity"]}
    return GenerationRecord(**values)
