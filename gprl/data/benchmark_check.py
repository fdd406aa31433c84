"""Data against the benchmark they are said to come from: the same states and actions, in its order.

A file from another tool names a benchmark only because the user says so (``benchmark=...``,
``--benchmark``), and a known reward function or a real-dynamics evaluation reads state
column i as the benchmark's state i. So before such data become ``Transitions``, their state
and action names are checked against the registry's, put in the benchmark's order, and the
benchmark supplies what the table cannot say: action bounds and the observation window.
A name this process does not know (an env from a package not imported) is kept as given and
checked by nothing: names read from files are never imported (:mod:`gprl.envs.registry`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from gprl.envs.registry import Benchmark, get_benchmark

__all__ = ["BenchmarkMatch", "known_entry", "match_benchmark"]


@dataclass(frozen=True)
class BenchmarkMatch:
    """The benchmark's id, the data's names in its order, and the defaults it gives."""

    benchmark: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    action_low: tuple[float, ...] | None
    action_high: tuple[float, ...] | None
    history: int


def known_entry(name: str | None) -> Benchmark | None:
    """The registry entry of ``name``; None for no name or one this process does not know."""
    if name is None:
        return None
    try:
        return get_benchmark(name)
    except (LookupError, ValueError, TypeError):
        return None


def match_benchmark(entry: Benchmark, state_names: Sequence[str], action_names: Sequence[str]) -> BenchmarkMatch:
    """Check the data's names against ``entry`` and order them as it does.

    Raises:
        ValueError: a count or a name that is not the benchmark's, naming both and the option
            that fixes it.
    """
    states = _ordered(entry.id, "state", entry.state_names, tuple(state_names))
    actions = _ordered(entry.id, "action", entry.action_names, tuple(action_names))
    return BenchmarkMatch(entry.id, states, actions, entry.action_low, entry.action_high, entry.history)


def _ordered(benchmark: str, kind: str, expected: tuple[str, ...] | None, given: tuple[str, ...]) -> tuple[str, ...]:
    """``given`` in the benchmark's order, where the benchmark names its variables."""
    if expected is None:
        return given
    if len(given) != len(expected):
        raise ValueError(
            f"{benchmark} has {len(expected)} {kind}(s) ({', '.join(expected)}), but the data have {len(given)} "
            f"({', '.join(given[:8])}{', ...' if len(given) > 8 else ''}); select one column per {kind} of the "
            f"benchmark with --{kind}s ({kind}s= in the ColumnLayout), or name another benchmark.")
    if set(given) != set(expected):
        foreign = [name for name in given if name not in expected]
        raise ValueError(
            f"{benchmark} names its {kind}s {', '.join(expected)}, but the data have {', '.join(foreign[:8])}; "
            f"give the selected columns the benchmark's names, in the order selected: --{kind}-names "
            f"{','.join(expected)} ({kind}_names=).")
    return expected
