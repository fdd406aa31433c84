"""The policy expression language: sympy functions, names, the front-format parser and printer.

The sympy expression is the canonical form of a policy; this package defines what may
appear in one and how it is written as text (``docs/front-format.md``). It knows nothing of
trees, torch or environments: :mod:`gprl.gp`, :mod:`gprl.policy` and the front files all
build on it.
"""

from gprl.expressions.formatting import format_expression
from gprl.expressions.functions import (
    DEFAULT_DIVISION_EPSILON,
    ProtectedDivision,
    absolute,
    hyperbolic_tangent,
    is_boolean,
    ite,
    pdiv,
    protected_division,
)
from gprl.expressions.grammar import node_counts, parse_expression
from gprl.expressions.names import (
    FUNCTION_NAMES,
    is_valid_variable_name,
    lagged_variable_names,
    variable_symbol,
)

__all__ = [
    "DEFAULT_DIVISION_EPSILON",
    "FUNCTION_NAMES",
    "ProtectedDivision",
    "absolute",
    "format_expression",
    "hyperbolic_tangent",
    "is_boolean",
    "is_valid_variable_name",
    "ite",
    "lagged_variable_names",
    "node_counts",
    "parse_expression",
    "pdiv",
    "protected_division",
    "variable_symbol",
]
