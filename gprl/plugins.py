"""Entry-point discovery: load one named extension on demand and check it.

Built-ins are declared as entry points in ``setup.cfg`` exactly like third-party
plugins, so there is one lookup path. Nothing is imported until it is asked for.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from importlib import metadata
from typing import Any

from gprl.exceptions import PluginError, UnknownNameError

GROUPS = ("gprl.world_models", "gprl.operators", "gprl.primitives", "gprl.baselines")

_KIND = {
    "gprl.world_models": "world model",
    "gprl.operators": "operator",
    "gprl.primitives": "primitive set",
    "gprl.baselines": "baseline",
}


def entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """Return the entry points of ``group`` by name (later distributions do not shadow earlier)."""
    found: dict[str, metadata.EntryPoint] = {}
    for entry_point in metadata.entry_points(group=group):
        found.setdefault(entry_point.name, entry_point)
    return found


def available(group: str) -> list[str]:
    """Return the sorted names registered in ``group``."""
    return sorted(entry_points(group))


def load(group: str, name: str, check: Callable[[Any], str | None] | None = None) -> Any:
    """Load the entry point ``name`` of ``group`` and validate it.

    Args:
        check: returns ``None`` when the loaded object is acceptable, else a reason.

    Raises:
        UnknownNameError: no entry point of that name; the message suggests close names.
        PluginError: the object failed to import or failed ``check``; names its distribution.
    """
    points = entry_points(group)
    if name not in points:
        raise UnknownNameError(unknown_name_message(name, group, sorted(points)))
    entry_point = points[name]
    distribution = _distribution_name(entry_point)
    try:
        loaded = entry_point.load()
    except Exception as error:  # any import failure inside a plugin is the plugin's fault
        raise PluginError(
            f"{_KIND.get(group, 'plugin')} {name!r} from distribution {distribution!r} "
            f"({entry_point.value}) failed to load: {error}"
        ) from error
    if check is not None:
        reason = check(loaded)
        if reason is not None:
            raise PluginError(
                f"{_KIND.get(group, 'plugin')} {name!r} from distribution {distribution!r} "
                f"({entry_point.value}) is invalid: {reason}"
            )
    return loaded


def unknown_name_message(name: str, group: str, names: list[str]) -> str:
    """Build the 'no X named Y, did you mean Z' message used by every registry."""
    kind = _KIND.get(group, group)
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    return (
        f"no {kind} named {name!r} in group {group!r}.{hint} "
        f"Available: {', '.join(names) if names else '(none)'}."
    )


def _distribution_name(entry_point: metadata.EntryPoint) -> str:
    dist = getattr(entry_point, "dist", None)
    return dist.name if dist is not None else "unknown"
