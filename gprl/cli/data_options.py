"""The data-file options of ``gprl fit``, ``run`` and ``evaluate``, mapped onto ``gprl.Transitions.load``.

The options only name what the Python API takes (``columns=ColumnLayout(...)``,
``state_names``, ``action_low``, ``benchmark``, ...), so reading a file from another tool is
the same code in Python and on the command line; the comma-separated lists are split here
so that a malformed one is a one-line error like any other.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from gprl.cli.main import COLUMN_OPTIONS, METADATA_OPTIONS

__all__ = ["check_data_options_apply", "load_options", "typed_benchmark"]

#: option (argparse dest) -> ColumnLayout field
LAYOUT_FIELDS = {"states": "states", "actions": "actions", "next_states": "next_states", "reward_column": "reward",
                 "terminal_column": "terminal", "episode_column": "episode", "step_column": "step"}
LISTS = ("states", "actions", "next_states", "state_names", "action_names")


def load_options(arguments: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :meth:`gprl.Transitions.load` from the options given (none: ``{}``);
    the benchmark is the command's business (``--benchmark``, ``run``'s argument, ``--env``)."""
    from gprl.data import ColumnLayout

    layout = {LAYOUT_FIELDS[name]: _value(arguments, name) for name in COLUMN_OPTIONS
              if getattr(arguments, name, None) is not None}
    options: dict[str, Any] = {"columns": ColumnLayout(**layout)} if layout else {}
    options.update({name: _value(arguments, name) for name in METADATA_OPTIONS
                    if getattr(arguments, name, None) is not None})
    return options


def typed_benchmark(name: str | None) -> str | None:
    """The id of a benchmark the user typed (``--benchmark``; it may import ``pkg.module:Env-v0``)."""
    if name is None:
        return None
    from gprl.envs.registry import get_benchmark

    return get_benchmark(name, allow_import=True).id


def check_data_options_apply(arguments: argparse.Namespace, data_flag: str = "--data") -> None:
    """Refuse data-file options without a data file to apply them to."""
    given = [name for name in (*COLUMN_OPTIONS, *METADATA_OPTIONS) if getattr(arguments, name, None) is not None]
    if given and getattr(arguments, "data", None) is None:
        flags = ", ".join("--" + name.replace("_", "-") for name in given)
        raise ValueError(f"{flags} describe{'s' if len(given) == 1 else ''} the columns of a data file; "
                         f"pass the file with {data_flag}.")


def _value(arguments: argparse.Namespace, name: str) -> Any:
    text = getattr(arguments, name)
    flag = "--" + name.replace("_", "-")
    if name in LISTS:
        return _split(text, flag)
    if name in ("action_low", "action_high"):
        return _numbers(text, flag)
    if not text:
        raise ValueError(f"{flag} must name a column, got an empty string.")
    return text


def _split(text: str, flag: str) -> tuple[str, ...]:
    names = tuple(name.strip() for name in text.split(","))
    if not all(names):
        raise ValueError(f"{flag}: expected comma-separated names like a,b,c, got {text[:80]!r} (an empty name).")
    return names


def _numbers(text: str, flag: str) -> tuple[float, ...]:
    parts = _split(text, flag)
    try:
        values = tuple(float(part) for part in parts)
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated numbers like -1,0.5, got {text[:80]!r}.") from None
    if not all(math.isfinite(value) for value in values):
        raise ValueError(f"{flag}: expected finite numbers, got {text[:80]!r}.")
    return values
