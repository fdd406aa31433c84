"""Guards of a run directory: one writer at a time, and a resume that continues the same run.

* :class:`RunLock` -- ``gprl run`` holds ``OUT/.gprl-run.lock`` (pid, host, start time) while
  it writes; a second run into the same ``--out`` is refused naming the first. A lock left by
  a killed run (its pid no longer lives on this host) is taken over.
* :func:`check_resume` -- ``--resume`` continues exactly the stored run: any requested setting
  that differs from ``config.json`` (other than how long to run) is refused by name, and so
  are ``--data``/``--model`` files whose contents differ from the ones the run was started
  on (SHA-256 in ``OUT/inputs.json``).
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

from gprl.atomic import write_json_atomically

__all__ = ["RunLock", "check_resume", "content_digest", "record_inputs", "run_finished"]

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


def record_inputs(directory: Path, *, data_path: Path | None = None, model_path: Path | None = None) -> None:
    """Digests of the run's data and model as saved in the run directory, and of the files
    given with ``--data`` and ``--model`` (a resume may name either copy)."""
    digests = {"data": content_digest(directory / "data.parquet"), "model": content_digest(directory / "model")}
    for label, given in (("data", data_path), ("model", model_path)):
        if given is not None:
            digests[f"given_{label}"] = content_digest(Path(given))
    write_json_atomically(directory / INPUTS_FILE, digests)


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
        if given is not None and label in stored and content_digest(Path(given)) not in (
                stored[label], stored.get(f"given_{label}")):
            raise ValueError(f"--resume: --{label} {given} is not the {label} this run was started on "
                             f"({directory / ('data.parquet' if label == 'data' else 'model')}); leave --{label} out "
                             "to continue with the run's own.")
