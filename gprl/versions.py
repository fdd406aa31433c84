"""Format versions of the files gprl writes: a file from a newer gprl is refused, saying so.

Fronts, policies and checkpoints carry a tag (``"gprl-front/1"``); data sidecars, model
descriptions and run configs an integer ``format_version``. A reader that meets a later
version than it knows cannot tell which keys changed meaning, so it refuses the file with one
line naming the version found, the one it reads, and the fix (a newer gprl), instead of a
misleading complaint about some key.
"""

from __future__ import annotations

__all__ = ["check_format_tag", "check_format_version"]


def check_format_tag(found: object, expected: str, source: str) -> None:
    """Refuse a format tag other than ``expected`` (``"name/N"``); a later ``name/M`` is called newer.

    Raises:
        ValueError: the tag is not ``expected``; the message names ``source``.
    """
    if found == expected:
        return
    name, _, version = expected.rpartition("/")
    tail = found[len(name) + 1:] if isinstance(found, str) and found.startswith(name + "/") else ""
    if tail.isdigit() and tail.isascii() and (len(tail) > 18 or int(tail) > int(version)):
        raise ValueError(f"{source}: was written by a newer gprl (format {_short(found)}; this gprl reads "
                         f"{expected!r}); upgrade gprl to read it.")
    raise ValueError(f"{source}: has format {_short(found)}; expected {expected!r} (is this a gprl file of "
                     "another kind?).")


def check_format_version(found: object, current: int, source: str, *, missing: int | None = None,
                         label: str = "format_version", verb: str = "read") -> int:
    """An integer ``format_version`` from 1 to ``current``; ``missing`` stands in for an absent one (None).

    ``label`` and ``verb`` word the message for a newer file ("model format", "load").

    Raises:
        ValueError: not a positive integer, or newer than ``current``; the message names ``source``.
    """
    if found is None and missing is not None:
        return missing
    if isinstance(found, bool) or not isinstance(found, int) or found < 1:
        raise ValueError(f"{source}: format_version must be a positive integer, got {_short(found)}.")
    if found > current:
        raise ValueError(f"{source} was written by a newer gprl ({label} {found}; this gprl reads up to "
                         f"{current}); upgrade gprl to {verb} it.")
    return found


def _short(value: object, limit: int = 40) -> str:
    """``repr`` of a value read from a file, cut short: a file may hold megabytes there."""
    if isinstance(value, str) and len(value) > limit:
        value = value[: limit - 3] + "..."
    text = repr(value)
    return text if len(text) <= limit + 2 else text[:limit] + "..."
