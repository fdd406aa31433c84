"""Atomic JSON checkpoints of a GP run: population, hall of fame, caches and every RNG state.

A run killed at any moment resumes from its last checkpoint and ends with exactly the
result an uninterrupted run would have had: everything random is drawn from one
``np.random.Generator`` whose bit-generator state is stored, floats are written with
``repr`` precision, and trees as DEAP prefix strings parsed back without ``eval``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gprl.versions import check_format_tag

CHECKPOINT_FORMAT = "gprl-checkpoint/1"


BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by :func:`gprl.atomic.write_json_atomically`, checking its format tag."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}; run without resume to start a new search.")
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise ValueError(f"checkpoint {path} is not valid JSON ({error}); delete it to start afresh.") from error
    if not isinstance(state, dict):
        raise ValueError(f"{path} is not a gprl checkpoint (a JSON object with format {CHECKPOINT_FORMAT!r} "
                         f"expected, got {type(state).__name__}).")
    check_format_tag(state.get("format"), CHECKPOINT_FORMAT, f"checkpoint {path}")
    return state


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    """The JSON-serialisable state of ``rng``'s bit generator."""
    return _jsonable(rng.bit_generator.state)


def restore_generator(state: dict[str, Any]) -> np.random.Generator:
    """A generator that continues exactly where the one saved in ``state`` stopped."""
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in BIT_GENERATORS:  # never look up whatever name a file holds
        raise ValueError(f"the checkpoint's random state names bit generator {str(name)[:40]!r}; "
                         f"expected one of {', '.join(BIT_GENERATORS)}.")
    bit_generator_class = getattr(np.random, name)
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


#: GPRL parameters a checkpoint must have been written with to continue (the others -- how
#: long to run, where to write, how to show progress, where to compute -- may change on resume)
RESUMABLE_CHANGES = ("n_generations", "max_seconds", "stagnation_generations", "checkpoint_path", "checkpoint_every",
                     "callbacks", "progress", "verbose", "backend")


def search_parameters(parameters: Mapping[str, Any]) -> dict[str, Any]:
    """The parameters that decide a run's result, as JSON values (callables by name)."""
    kept = {name: value for name, value in sorted(parameters.items()) if name not in RESUMABLE_CHANGES}
    # One canonical JSON form (tuples as lists, objects by their type), as it reads back from a file.
    return json.loads(json.dumps(_jsonable(kept), default=lambda value: f"<{type(value).__name__}>", allow_nan=True))


def checksum(state: Mapping[str, Any]) -> str:
    """SHA-256 of the state's canonical JSON without its ``checksum`` entry."""
    body = {key: value for key, value in state.items() if key != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, allow_nan=True).encode()).hexdigest()


def check_checkpoint(state: Mapping[str, Any], parameters: Mapping[str, Any], path: str, *,
                     max_fitness: float | None) -> None:
    """Refuse a damaged or edited checkpoint, one of another search, or impossible cached fitness.

    Raises:
        ValueError: naming what does not match (the first differing parameter, say).
    """
    if "checksum" in state and state["checksum"] != checksum(state):
        raise ValueError(f"checkpoint {path} was modified or damaged (its checksum does not match); "
                         "delete it to start the run afresh.")
    saved = state.get("search_parameters")
    if isinstance(saved, dict):
        wanted = search_parameters(parameters)
        for name in sorted(set(saved) | set(wanted)):
            if saved.get(name) != wanted.get(name):
                raise ValueError(f"checkpoint {path} is of a search with {name}={str(saved.get(name))[:60]}, not "
                                 f"{str(wanted.get(name))[:60]}; resume with the original settings or start a new run.")
    cache = state.get("fitness_cache")
    entries = cache.get("entries") if isinstance(cache, dict) else None
    for item in entries if isinstance(entries, list) else []:
        number = item[1] if isinstance(item, list) and len(item) == 2 else None
        if not isinstance(number, (int, float)) or isinstance(number, bool):
            raise ValueError(f"checkpoint {path} has a fitness-cache entry that is not [key, number]; delete it.")
        try:
            number = float(number)
        except OverflowError:  # an integer beyond float's range
            number = math.inf
        if not math.isfinite(number) or (max_fitness is not None and number > max_fitness + 1e-9):
            raise ValueError(f"checkpoint {path} caches a fitness of {number!r}, impossible on this task "
                             f"(at most {max_fitness!r}); delete the checkpoint to start afresh.")
