"""Guards of a run directory: one writer at a time, and a resume that continues the same run.

* :class:`RunLock` -- ``gprl run`` holds ``OUT/.gprl-run.lock`` (pid, host, start time) while
  it writes; a second run into the same ``--out`` is refused naming the first. A lock left by
  a killed run (its pid no longer lives on this host) is taken over.
* :func:`check_resume` -- ``--resume`` continues exactly the stored run: any requested setting
  that differs from ``config.json`` (other than how long to run) is refused by name, and so
  are ``--data``/``--model`` files whose contents differ from the ones the run was started
  on (SHA-256 in ``OUT/inputs.json``). A data file passes when its bytes or its values match:
  Parquet bytes also record the writer's version, so a pyarrow upgrade alone changes them.
* :func:`run_finished` -- whether a run wrote all its results.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gprl.atomic import write_json_atomically

__all__ = ["RunLock", "check_resume", "content_digest", "record_inputs", "record_data_values", "run_finished",
           "values_digest"]

LOCK_FILE = ".gprl-run.lock"
INPUTS_FILE = "inputs.json"
RESUME_MAY_CHANGE = ("n_generations", "max_seconds", "eval_seed")
#: What ``gprl run`` writes after its search, in order: a run killed before the last has to be
#: resumed (from its final checkpoint, which only evaluates the front again).
RESULT_FILES = ("history.csv", "front_history.csv", "front.json", "front_real.csv", "zero_action_real.csv",
                "reference_real.csv")
#: Written by every gprl that had ``gprl run`` (the reference tables came later).
_ALWAYS_WRITTEN = ("history.csv", "front.json", "front_real.csv")


def run_finished(directory: Path) -> bool:
    """Whether the run in ``directory`` wrote all its :data:`RESULT_FILES`: a run that lacks some
    of the later ones but keeps its checkpoint was killed while it evaluated, and resumes; one
    without a checkpoint either is from a gprl before those files (committed results keep no
    checkpoint) and is as finished as it can be."""
    directory = Path(directory)
    if not all((directory / name).is_file() for name in _ALWAYS_WRITTEN):
        return False
    return all((directory / name).is_file() for name in RESULT_FILES) or not (directory / "checkpoint.json").is_file()


class RunLock:
    """Exclusive use of a run directory while a run writes it (a context manager)."""

    def __init__(self, directory: Path) -> None:
        self.path = Path(directory) / LOCK_FILE
        self._held = False

    def __enter__(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                descriptor = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder is not None and self._alive(holder):
                    raise ValueError(
                        f"{self.path.parent} is being written by another gprl run (pid {holder.get('pid')} on "
                        f"{holder.get('host')}, since {holder.get('started')}); wait for it to finish or choose "
                        "another --out.") from None
                self.path.unlink(missing_ok=True)  # a killed run's lock
                continue
            with os.fdopen(descriptor, "w") as handle:
                json.dump({"pid": os.getpid(), "host": socket.gethostname(),
                           "started": time.strftime("%Y-%m-%d %H:%M:%S")}, handle)
            self._held = True
            return self
        raise ValueError(f"could not lock {self.path.parent}; remove {self.path} if no run is writing there.")

    def __exit__(self, *exc: object) -> None:
        if self._held:
            self.path.unlink(missing_ok=True)
            self._held = False

    def _holder(self) -> dict[str, Any] | None:
        try:
            holder = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return holder if isinstance(holder, dict) else None

    @staticmethod
    def _alive(holder: dict[str, Any]) -> bool:
        """Whether the lock's run may still be writing: a live pid on this host, or any other host."""
        pid = holder.get("pid")
        if holder.get("host") != socket.gethostname():
            return True
        if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0 or pid == os.getpid():
            return False
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # a live process of another user
            return True
        return True


def content_digest(path: Path) -> str:
    """SHA-256 of a file, or of a model directory's weights (``weights.pt`` files, names and
    contents in name order: ``model.json`` also records how a copy was made, not what it is)."""
    digest = hashlib.sha256()
    files = sorted(Path(path).rglob("weights.pt")) if Path(path).is_dir() else [Path(path)]
    for file in files:
        digest.update(str(file.relative_to(path) if Path(path).is_dir() else file.name).encode())
        with open(file, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def values_digest(path: Path) -> str:
    """SHA-256 of a transitions file's gprl metadata, column names, dtypes and values: what the
    data are, not how a library version wrote them (pyarrow 27 wrote other bytes for the same
    table than 26.0.1, and a resume after that upgrade was refused)."""
    from gprl.data.io import read_table

    frame, metadata = read_table(path)
    digest = hashlib.sha256(json.dumps(metadata, sort_keys=True).encode())
    for name in frame.columns:
        column = frame[name]
        digest.update(f"\0{name}\0{column.dtype}\0".encode())
        if pd.api.types.is_numeric_dtype(column.dtype) or pd.api.types.is_bool_dtype(column.dtype):
            digest.update(np.ascontiguousarray(column.to_numpy()).tobytes())
        else:  # object or string columns: their text, not the addresses of Python objects
            digest.update("\0".join(map(str, column.tolist())).encode())
    return digest.hexdigest()


def record_inputs(directory: Path, *, data_path: Path | None = None, model_path: Path | None = None) -> None:
    """Digests of the run's data (bytes and values) and model as saved in the run directory, and
    of the files given with ``--data`` and ``--model`` (a resume may name either copy)."""
    digests = {"data": content_digest(directory / "data.parquet"), "model": content_digest(directory / "model"),
               "data_values": values_digest(directory / "data.parquet")}
    for label, given in (("data", data_path), ("model", model_path)):
        if given is not None:
            digests[f"given_{label}"] = content_digest(Path(given))
    if data_path is not None:
        digests["given_data_values"] = values_digest(Path(data_path))
    write_json_atomically(directory / INPUTS_FILE, digests)


def record_data_values(directory: Path) -> bool:
    """Add the values digest of the run's own data to an ``inputs.json`` written before gprl
    recorded one, so that later resumes accept the same data written by another pyarrow.
    The run's ``data.parquet`` is what the search runs on (a given file was checked by its
    bytes before it was copied there). Returns whether the file was changed."""
    inputs_file, data_file = directory / INPUTS_FILE, directory / "data.parquet"
    if not inputs_file.is_file() or not data_file.is_file():
        return False
    stored = json.loads(inputs_file.read_text(encoding="utf-8"))
    if "data_values" in stored:
        return False
    write_json_atomically(inputs_file, {**stored, "data_values": values_digest(data_file)})
    return True


def check_resume(directory: Path, requested: dict[str, Any], saved: dict[str, Any], *,
                 data_path: Path | None, model_path: Path | None) -> None:
    """Refuse a resume that would not continue the stored run (see the module docstring)."""
    for name in sorted(set(requested) | set(saved)):
        if name in RESUME_MAY_CHANGE:
            continue
        if requested.get(name) != saved.get(name):
            raise ValueError(
                f"--resume: {directory} holds a run with {name}={saved.get(name)!r}, but {requested.get(name)!r} was "
                f"asked for; resume with the original settings (only --n-generations, --max-seconds and --eval-seed may change) "
                "or start a new run with another --out.")
    inputs_file = directory / INPUTS_FILE
    stored = json.loads(inputs_file.read_text(encoding="utf-8")) if inputs_file.is_file() else {}
    for label, given in (("data", data_path), ("model", model_path)):
        if given is not None and label in stored and not _same_input(label, Path(given), stored):
            raise ValueError(f"--resume: --{label} {given} is not the {label} this run was started on "
                             f"({directory / ('data.parquet' if label == 'data' else 'model')}); leave --{label} out "
                             "to continue with the run's own.")


def _same_input(label: str, given: Path, stored: dict[str, Any]) -> bool:
    """Whether ``given`` holds the run's data or model: the same bytes, or for data the same
    values (digests recorded since gprl kept them; older runs compare bytes only)."""
    if content_digest(given) in (stored[label], stored.get(f"given_{label}")):
        return True
    if label != "data":
        return False  # a model's weights are compared by their bytes only
    recorded = {stored.get("data_values"), stored.get("given_data_values")} - {None}
    return bool(recorded) and values_digest(given) in recorded
