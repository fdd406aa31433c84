"""Atomic JSON checkpoints of a GP run: population, hall of fame, caches and every RNG state.

A run killed at any moment resumes from its last checkpoint and ends with exactly the
result an uninterrupted run would have had: everything random is drawn from one
``np.random.Generator`` whose bit-generator state is stored, floats are written with
``repr`` precision, and trees as DEAP prefix strings parsed back without ``eval``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

CHECKPOINT_FORMAT = "gprl-checkpoint/1"


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by :func:`gprl.atomic.write_json_atomically`, checking its format tag."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}; run without resume to start a new search.")
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise ValueError(f"checkpoint {path} is not valid JSON ({error}); delete it to start afresh.") from error
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"{path} is not a gprl checkpoint (format {CHECKPOINT_FORMAT!r} expected, got {found!r}).")
    return state


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    """The JSON-serialisable state of ``rng``'s bit generator."""
    return _jsonable(rng.bit_generator.state)


def restore_generator(state: dict[str, Any]) -> np.random.Generator:
    """A generator that continues exactly where the one saved in ``state`` stopped."""
    bit_generator_class = getattr(np.random, state["bit_generator"])
    bit_generator = bit_generator_class()
    bit_generator.state = state
    return np.random.Generator(bit_generator)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _jsonable(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.integer):
        return int(value)
    return value
