"""Atomic JSON checkpoints of a GP run: population, hall of fame, caches and every RNG state.

A run killed at any moment resumes from its last checkpoint and ends with exactly the
result an uninterrupted run would have had: everything random is drawn from one
``np.random.Generator`` whose bit-generator state is stored, floats are written with
``repr`` precision, and trees as DEAP prefix strings parsed back without ``eval``.

The fitness cache (up to 100,000 expressions with their returns, about 14 MB on cart-pole,
where the rest of a checkpoint is under 1 MB) goes to a file of its own beside it,
``checkpoint.cache.json``, so that the checkpoint alone is small enough to commit and carry
to another machine. Resumed with its cache file, a run ends exactly as if never stopped.
Resumed without it (a fresh clone), the cached policies are rolled out again when they
come back. Their returns are the same, except where the cache held the return of a policy
whose expression equals this one's but rounds differently (``x*(c1*c2)`` against the
folded ``x*c3``); the cache keys promise equality only up to float rounding
(:class:`~gprl.gp.cache_key.SimplifiedKey`).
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
CACHE_FORMAT = "gprl-fitness-cache/1"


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


def check_checkpoint(state: Mapping[str, Any], wanted: Mapping[str, Any], path: str, *,
                     max_fitness: float | None) -> None:
    """Refuse a damaged or edited checkpoint, one of another search, or impossible cached fitness.

    Args:
        wanted: the resuming run's :func:`search_parameters`.

    Raises:
        ValueError: naming what does not match (the first differing parameter, say).
    """
    if "checksum" in state and state["checksum"] != checksum(state):
        raise ValueError(f"checkpoint {path} was modified or damaged (its checksum does not match); "
                         "delete it to start the run afresh.")
    saved = state.get("search_parameters")
    if isinstance(saved, dict):
        difference = _first_difference(saved, dict(wanted))
        if difference is not None:
            name, was, asked = difference
            raise ValueError(f"checkpoint {path} is of a search with {name}={str(was)[:60]}, not "
                             f"{str(asked)[:60]}; resume with the original settings or start a new run.")
    cache = state.get("fitness_cache")
    entries = cache.get("entries") if isinstance(cache, dict) else None
    check_cache_entries(entries if isinstance(entries, list) else [], f"checkpoint {path}", max_fitness=max_fitness,
                        remedy="; delete the checkpoint to start afresh")


def _first_difference(saved: Mapping[str, Any], wanted: Mapping[str, Any],
                      prefix: str = "") -> tuple[str, Any, Any] | None:
    """The first setting (by name; ``outer.inner`` inside a nested one) whose values differ, or None."""
    for name in sorted(set(saved) | set(wanted), key=str):
        was, asked = saved.get(name), wanted.get(name)
        if was != asked:
            if isinstance(was, dict) and isinstance(asked, dict):
                return _first_difference(was, asked, f"{prefix}{name}.")
            return f"{prefix}{name}", was, asked
    return None


def check_cache_entries(entries: list[Any], where: str, *, max_fitness: float | None, remedy: str = "") -> None:
    """Refuse fitness-cache entries that are not ``[key, number]`` or hold a fitness the task cannot give.

    Raises:
        ValueError: naming ``where`` (the file) and the first bad entry's value.
    """
    for item in entries:
        number = item[1] if isinstance(item, list) and len(item) == 2 else None
        if not isinstance(number, (int, float)) or isinstance(number, bool):
            raise ValueError(f"{where} has a fitness-cache entry that is not [key, number]{remedy}.")
        try:
            number = float(number)
        except OverflowError:  # an integer beyond float's range
            number = math.inf
        if not math.isfinite(number) or (max_fitness is not None and number > max_fitness + 1e-9):
            raise ValueError(f"{where} caches a fitness of {number!r}, impossible on this task "
                             f"(at most {max_fitness!r}){remedy}.")


def cache_file_of(checkpoint_path: str | os.PathLike[str]) -> Path:
    """Where the fitness cache of the checkpoint at ``checkpoint_path`` goes (``checkpoint.cache.json``)."""
    path = Path(checkpoint_path)
    return path.with_name(f"{path.stem}.cache{path.suffix or '.json'}")


def cache_file_state(entries: list[list[Any]], *, generation: int, parameters: Mapping[str, Any]) -> dict[str, Any]:
    """The content of a cache file: the entries, and which run and generation they belong to.

    Args:
        parameters: the run's :func:`search_parameters` (a digest of them is stored), so a
            cache is never joined to another run's checkpoint.
    """
    state = {"format": CACHE_FORMAT, "generation": int(generation),
             "search_parameters_sha256": checksum({"search_parameters": parameters}), "entries": entries}
    state["checksum"] = checksum(state)
    return state


def read_cache_entries(checkpoint_path: str | os.PathLike[str], *, generation: int, parameters: Mapping[str, Any],
                       max_fitness: float | None) -> tuple[list[list[Any]], str | None]:
    """The cache entries saved beside a checkpoint, or none with the reason they cannot be used.

    A cache is optional: a run resumes without it (rolling the policies it held out again),
    so a missing, damaged or mismatched file is reported, never fatal. Mismatched means of
    another generation (a run killed between writing the cache and the checkpoint) or of
    another search.

    Returns:
        ``(entries, None)``, or ``([], reason)`` where the file exists but cannot be used, or
        ``([], None)`` where there is none.
    """
    path = cache_file_of(checkpoint_path)
    if not path.is_file():
        return [], None
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(state, dict):
            raise ValueError(f"it holds a {type(state).__name__}, not a JSON object")
        check_format_tag(state.get("format"), CACHE_FORMAT, "its format tag")
        if state.get("checksum") != checksum(state):
            raise ValueError("it was modified or damaged (its checksum does not match)")
        if state.get("search_parameters_sha256") != checksum({"search_parameters": dict(parameters)}):
            raise ValueError("it is of a search with other parameters")
        if state.get("generation") != generation:
            raise ValueError(f"it is of generation {str(state.get('generation'))[:20]}, not the checkpoint's "
                             f"{generation} (the run was stopped between writing the two)")
        entries = state.get("entries")
        if not isinstance(entries, list):
            raise ValueError("its entries are not a list")
        check_cache_entries(entries, "it", max_fitness=max_fitness)
    except (OSError, UnicodeDecodeError, ValueError) as error:
        return [], f"{path} was not used: {str(error).rstrip('.')[:300]}"
    return entries, None
