"""Transitions files: CSV with a JSON sidecar, or Parquet with the metadata in its schema.

A batch of data outlives the process that collected it, and the table alone does not say
which variables are states, what the action bounds are or which benchmark it came from.
So every file carries that metadata: a CSV file ``data.csv`` in a sidecar
``data.csv.meta.json``, a Parquet file in its schema metadata under the key ``"gprl"``. Both
hold the same JSON object: ``format``, ``format_version`` and :meth:`Transitions.metadata`.

Reading a file never imports anything: a ``benchmark`` it names is kept as a string, so a
file cannot make gprl run code (see :mod:`gprl.envs.registry`).
"""

from __future__ import annotations

import csv
import json
import logging
import os
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from gprl.atomic import write_atomically, write_text_atomically
from gprl.data import validation

if TYPE_CHECKING:
    from gprl.data.transitions import Transitions

logger = logging.getLogger(__name__)

FORMAT_NAME = validation.FORMAT_NAME
FORMAT_VERSION = validation.FORMAT_VERSION
PARQUET_METADATA_KEY = b"gprl"
SIDECAR_SUFFIX = ".meta.json"
SUPPORTED_SUFFIXES = (".csv", ".parquet")


def save_transitions(transitions: Transitions, path: str | os.PathLike[str]) -> Path:
    """Write to ``.csv`` (plus a ``.meta.json`` sidecar) or ``.parquet``, atomically."""
    path = Path(path)
    suffix = file_format(path)
    metadata = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, **transitions.metadata()}
    text = json.dumps(metadata, indent=2)
    if suffix == ".csv":
        write_atomically(path, lambda temporary: transitions.frame.to_csv(temporary, index=False))
        write_text_atomically(sidecar_path(path), text)
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(transitions.frame, preserve_index=False)
        schema_metadata = {**(table.schema.metadata or {}), PARQUET_METADATA_KEY: text.encode()}
        table = table.replace_schema_metadata(schema_metadata)
        write_atomically(path, lambda temporary: pq.write_table(table, temporary))
    logger.info("saved %d transitions to %s", len(transitions), path)
    return path


def read_table(path: str | os.PathLike[str]) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The table of a transitions file and its stored metadata (empty for other tools' files).

    Raises:
        FileNotFoundError: there is no file at ``path``.
        ValueError: unsupported suffix, an empty file, unreadable Parquet or bad metadata.
    """
    path = Path(path)
    suffix = file_format(path)
    if not path.exists():
        raise FileNotFoundError(f"no transitions file at {path}.")
    if path.stat().st_size == 0:
        raise ValueError(f"transitions file {path} is empty (0 bytes); expected a header and rows.")
    return _read_csv(path) if suffix == ".csv" else _read_parquet(path)


def merged_metadata(stored: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Stored metadata with the caller's non-``None`` overrides on top (``Transitions.from_frame``
    gives what neither sets its default: the benchmark's, else the data's)."""
    return {**stored, **{key: value for key, value in overrides.items() if value is not None}}


def file_format(path: Path) -> str:
    """The lower-case suffix of ``path`` if gprl can read and write it, else a ``ValueError``."""
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise ValueError(
            f"unsupported transitions file suffix {path.suffix!r} in {str(path)!r}; "
            f"use one of {list(SUPPORTED_SUFFIXES)}."
        )
    return suffix


def sidecar_path(path: Path) -> Path:
    """Where the metadata of the CSV file ``path`` lives: ``<file>.meta.json``."""
    return path.with_name(path.name + SIDECAR_SUFFIX)


def _read_csv(path: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    try:
        frame = pd.read_csv(path)  # pandas >= 3 parses floats exactly (round trip)
    except pd.errors.EmptyDataError as error:
        raise ValueError(f"transitions file {path} is empty; expected a header and rows.") from error
    _check_unique_header(path, frame.columns)
    sidecar = sidecar_path(path)
    stored = validation.parse_metadata(sidecar.read_text(), sidecar) if sidecar.exists() else {}
    return frame, stored


def _read_parquet(path: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        names = pq.read_schema(path).names
    except pa.ArrowInvalid as error:
        raise ValueError(f"{path} is not a readable Parquet file: {error}") from error
    _check_unique(path, [str(name) for name in names])  # before pyarrow's own, longer refusal
    try:
        table = pq.read_table(path)
    except pa.ArrowInvalid as error:
        raise ValueError(f"{path} is not a readable Parquet file: {error}") from error
    text = (table.schema.metadata or {}).get(PARQUET_METADATA_KEY)
    stored = validation.parse_metadata(text.decode(), path) if text is not None else {}
    return table.to_pandas(), stored


def _check_unique_header(path: Path, columns: pd.Index) -> None:
    """pandas renames a repeated CSV header ``x`` to ``x.1``; read the header itself to refuse it."""
    if not any("." in str(column) for column in columns):
        return  # no name that pandas could have made up
    with open(path, newline="", encoding="utf-8", errors="replace") as handle:
        header = next(csv.reader(handle), [])
    _check_unique(path, header)


def _check_unique(path: Path, names: list[str]) -> None:
    counts = Counter(names)
    repeated = [name for name, count in counts.items() if count > 1]
    if repeated:
        name = repeated[0]
        positions = [index for index, column in enumerate(names) if column == name]
        raise ValueError(f"{path} has {counts[name]} columns named {name[:80]!r} (columns "
                         f"{', '.join(str(i) for i in positions[:4])}, counted from 0); rename them so that "
                         "each name is unique.")
