"""Names in the policy language: variable symbols, lagged input names and reserved words.

A variable of a policy is a real sympy symbol named like the state variable; with a history
of observations the inputs are the lagged names ``{name}_{lag}``. Words that the grammar
itself uses (``and``, ``or``, ``True``, ``False`` and the function names) and Python keywords
cannot name a variable, so a front file never reads ambiguously.
"""

from __future__ import annotations

import keyword
import re
from collections.abc import Sequence
from functools import lru_cache

import sympy

__all__ = [
    "FUNCTION_NAMES",
    "RESERVED_WORDS",
    "is_valid_variable_name",
    "lagged_variable_names",
    "variable_symbol",
]

#: The functions of the grammar, as written in the text.
FUNCTION_NAMES = ("tanh", "abs", "if")
#: Words of the grammar that cannot name a variable.
RESERVED_WORDS = frozenset({"and", "or", "True", "False", *FUNCTION_NAMES})


@lru_cache(maxsize=4096)
def variable_symbol(name: str) -> sympy.Symbol:
    """Return the sympy symbol of an input variable (real, so that ``Abs(x)**2`` is ``x**2``)."""
    return sympy.Symbol(name, real=True)


def lagged_variable_names(variables: Sequence[str], history: int) -> tuple[str, ...]:
    """Return the policy input names: the variables, or ``{name}_{lag}`` for lag 0..history-1.

    The order is lag-major (all variables at lag 0, then lag 1, ...), which is the order of a
    ``(n, history, n_variables)`` window reshaped to ``(n, history * n_variables)``.
    """
    if isinstance(history, bool) or not isinstance(history, int) or history < 0:
        raise ValueError(f"history must be a non-negative integer, got {history!r}.")
    if history == 0:
        return tuple(variables)
    return tuple(f"{name}_{lag}" for lag in range(history) for name in variables)


def is_valid_variable_name(name: object) -> bool:
    """Whether ``name`` can be a variable in the grammar (an identifier, not a reserved word)."""
    return (
        isinstance(name, str)
        and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) is not None
        and name not in RESERVED_WORDS
        and not keyword.iskeyword(name)
    )
