"""Identifiers of an exported function: the policy's own names where the language allows them.

A plant engineer reads ``theta_dot`` more easily than ``input_1``, so inputs and actions keep
their names unless a name is a keyword of the target language, is not an identifier there,
or collides with another (Structured Text ignores case). Then a positional name is used,
and the comment above the function says which input is which.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

__all__ = ["c_like_identifier", "choose_names"]


def choose_names(wanted: Sequence[str], fallback: Callable[[int], str], *, valid: Callable[[str], bool],
                 reserved: set[str], case_sensitive: bool = True) -> list[str]:
    """One identifier per wanted name: the name itself where ``valid`` and free, else ``fallback(i)``.

    ``reserved`` holds the keywords and the generated names the printer uses itself; a
    fallback is assumed to be valid and outside ``reserved``, and is made unique with a suffix.
    """
    fold = (lambda name: name) if case_sensitive else str.lower
    taken = {fold(name) for name in reserved}
    names = []
    for index, name in enumerate(wanted):
        chosen = name if valid(name) and fold(name) not in taken else fallback(index)
        suffix = 1
        base = chosen
        while fold(chosen) in taken:
            chosen = f"{base}_{suffix}" if not base.endswith("_") else f"{base}{suffix}"
            suffix += 1
        taken.add(fold(chosen))
        names.append(chosen)
    return names


def c_like_identifier(name: str) -> bool:
    """Letters, digits and underscores, not starting with a digit."""
    return re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) is not None
