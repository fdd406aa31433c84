"""The front-format printer: sympy to text that parses back to the same expression.

Numbers are printed with ``repr`` of a float64, so a printed policy reproduces exactly, and
parentheses are placed by precedence level so that the text parses back to the very
expression it came from. Whatever the grammar cannot say (``>=``, true division by a
variable, ``sin``, a non-finite constant) is refused by name rather than approximated.
(Trees print node for node with :func:`gprl.gp.individual.tree_to_text`; this module
prints sympy.)
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy

from gprl.expressions.functions import ProtectedDivision, is_boolean, ite
from gprl.expressions.names import is_valid_variable_name

__all__ = ["format_expression"]

_OR, _AND, _COMPARISON, _SUM, _TERM, _UNARY, _ATOM = range(1, 8)
_MAX_POWER = 64


def _wrap(printed: tuple[str, int], minimum: int, *, no_leading_minus: bool = False) -> str:
    text, precedence = printed
    if precedence < minimum or (no_leading_minus and text.startswith("-")):
        return f"({text})"
    return text


def _format_float(value: float) -> tuple[str, int]:
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(
            f"the constant {value!r} cannot be written in the front format (numbers are finite); "
            "fold or drop the non-finite part before saving."
        )
    text = repr(float(value))
    return text, (_UNARY if text.startswith("-") else _ATOM)


def _format_number(expr: sympy.Expr) -> tuple[str, int]:
    if isinstance(expr, sympy.Integer):
        text = str(int(expr))
        return text, (_UNARY if text.startswith("-") else _ATOM)
    if isinstance(expr, sympy.Rational):
        return f"{expr.p}/{expr.q}", _TERM
    return _format_float(float(expr))


def _product(factors: Sequence[sympy.Expr]) -> tuple[str, int]:
    texts = []
    for factor in factors:
        if isinstance(factor, sympy.Pow):
            exponent = factor.exp
            if not (isinstance(exponent, sympy.Integer) and 0 < int(exponent) <= _MAX_POWER):
                raise ValueError(
                    f"the power {factor} cannot be written in the front format: '/' there is "
                    "protected division, and only products of a factor with itself are allowed."
                )
            base = _wrap(_format(factor.base), _UNARY, no_leading_minus=True)
            texts.extend([base] * int(exponent))
        else:
            texts.append(_wrap(_format(factor), _UNARY, no_leading_minus=bool(texts)))
    return "*".join(texts), (_TERM if len(texts) > 1 else _UNARY)


def _is_sum(factor: sympy.Expr) -> bool:
    base = factor.base if isinstance(factor, sympy.Pow) else factor
    return isinstance(base, sympy.Add)


def _format_mul(expr: sympy.Mul) -> tuple[str, int]:
    coefficient, rest = expr.as_coeff_Mul()  # any number, not only a rational
    if rest == 1:
        return _format(coefficient)
    # sympy distributes a number over a sum ("2*(x + 1)" is 2*x + 2), so a sum must not
    # come right after the coefficient: sums go last, or the product is parenthesised.
    factors = sorted(sympy.Mul.make_args(rest), key=_is_sum)
    body, body_precedence = _product(factors)
    if coefficient != 1 and _is_sum(factors[0]):
        body, body_precedence = f"({body})", _ATOM
    if isinstance(coefficient, sympy.Rational) and coefficient.q != 1:
        numerator = int(coefficient.p)
        text = {1: body, -1: "-" + body}.get(numerator, f"{numerator}*{body}")
        return f"{text}/{coefficient.q}", _TERM
    if coefficient == 1:
        return body, body_precedence
    if coefficient == -1:
        return "-" + body, _UNARY if body_precedence >= _UNARY else _TERM
    number_text, _ = _format_number(coefficient)
    return f"{number_text}*{body}", _TERM


def _format_add(expr: sympy.Add) -> tuple[str, int]:
    terms = list(expr.as_ordered_terms())
    # Lead with a positive term where there is one: "x - 2" reads better than "-2 + x".
    for index, term in enumerate(terms):
        if not term.could_extract_minus_sign():
            terms.insert(0, terms.pop(index))
            break
    text = _wrap(_format(terms[0]), _SUM)
    for term in terms[1:]:
        if term.could_extract_minus_sign():
            text += " - " + _wrap(_format(-term), _TERM, no_leading_minus=True)
        else:
            text += " + " + _wrap(_format(term), _TERM, no_leading_minus=True)
    return text, _SUM


def _format(expr: sympy.Basic) -> tuple[str, int]:
    """Print ``expr`` and return the text with its precedence level."""
    if expr is sympy.true:
        return "True", _ATOM
    if expr is sympy.false:
        return "False", _ATOM
    if isinstance(expr, sympy.Symbol):
        if not is_valid_variable_name(expr.name):
            raise ValueError(f"the symbol name {expr.name!r} is not a valid variable name.")
        return expr.name, _ATOM
    if isinstance(expr, sympy.Number):
        return _format_number(expr)
    if isinstance(expr, sympy.Add):
        return _format_add(expr)
    if isinstance(expr, sympy.Mul):
        return _format_mul(expr)
    if isinstance(expr, sympy.Pow):
        return _product([expr])
    if isinstance(expr, ProtectedDivision):
        numerator, denominator = expr.args
        left = _wrap(_format(numerator), _TERM)
        right = _wrap(_format(denominator), _UNARY, no_leading_minus=True)
        return f"{left} / {right}", _TERM
    if isinstance(expr, ite):
        return "if({}, {}, {})".format(*(_format(argument)[0] for argument in expr.args)), _ATOM
    if isinstance(expr, sympy.tanh):
        return f"tanh({_format(expr.args[0])[0]})", _ATOM
    if isinstance(expr, sympy.Abs):
        return f"abs({_format(expr.args[0])[0]})", _ATOM
    if isinstance(expr, (sympy.StrictGreaterThan, sympy.StrictLessThan)):
        operator = ">" if isinstance(expr, sympy.StrictGreaterThan) else "<"
        left, right = (_wrap(_format(argument), _SUM) for argument in expr.args)
        return f"{left} {operator} {right}", _COMPARISON
    if isinstance(expr, sympy.And):
        return " and ".join(_wrap(_format(argument), _COMPARISON) for argument in expr.args), _AND
    if isinstance(expr, sympy.Or):
        return " or ".join(_wrap(_format(argument), _AND) for argument in expr.args), _OR
    if getattr(expr, "is_number", False) and not is_boolean(expr):
        try:
            return _format_float(float(expr))
        except TypeError:
            pass
    raise ValueError(
        f"{type(expr).__name__} ({expr}) cannot be written in the front format; it allows "
        "+ - * / (protected), > <, and, or, tanh, abs, if, numbers and variables."
    )


def format_expression(expr: sympy.Basic) -> str:
    """Print a sympy expression in the front format, so that parsing it gives ``expr`` back.

    Raises:
        ValueError: if the expression uses something the grammar lacks (``>=``, true division
            by a variable, ``sin``, ...), naming it.
    """
    return _format(expr)[0]
