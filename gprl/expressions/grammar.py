"""The front-format parser: text to sympy, by a grammar that never evaluates anything.

A policy file must be readable without executing anything, so text is turned into sympy by a
small recursive-descent parser that only knows the grammar of ``docs/front-format.md``::

    expr    := or_expr
    or_expr := and_expr ("or" and_expr)*
    and_expr:= cmp ("and" cmp)*
    cmp     := sum ((">" | "<") sum)?
    sum     := term (("+" | "-") term)*
    term    := unary (("*" | "/") unary)*
    unary   := "-" unary | atom
    atom    := NUMBER | "True" | "False" | NAME | FUNC "(" expr ("," expr)* ")" | "(" expr ")"
    FUNC    := "tanh" | "abs" | "if"

``a / b`` becomes :func:`~gprl.expressions.functions.protected_division` and ``if(c, a, b)``
:class:`~gprl.expressions.functions.ite`. Errors name the offending token and its position,
and the length and nesting of the text are limited, so no input can exhaust the parser.
(:mod:`gprl.expressions.formatting` prints the other way.)
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from typing import Any

import sympy

from gprl.expressions.functions import (
    DEFAULT_DIVISION_EPSILON,
    absolute,
    hyperbolic_tangent,
    ite,
    protected_division,
)
from gprl.expressions.names import (
    FUNCTION_NAMES,
    RESERVED_WORDS,
    is_valid_variable_name,
    variable_symbol,
)

__all__ = ["node_counts", "parse_expression"]

_FUNCTION_ARITY = {"tanh": 1, "abs": 1, "if": 3}
_MAX_NESTING = 100
_MAX_LENGTH = 200_000

_TOKEN_PATTERN = re.compile(
    r"""
    (?P<space>\s+)
    |(?P<number>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)
    |(?P<name>[A-Za-z_][A-Za-z0-9_]*)
    |(?P<string>'[^']*'?|"[^"]*"?)
    |(?P<operator>[-+*/<>(),])
    """,
    re.VERBOSE,
)
_CHARACTER_HINTS = {
    ".": "attribute access is not part of the grammar",
    "[": "indexing is not part of the grammar",
    "=": "only '>' and '<' compare",
    "!": "only '>' and '<' compare",
    "&": "write 'and'",
    "|": "write 'or'",
    "~": "negation is not part of the grammar",
    "^": "powers are written as products",
    "%": "the grammar has no modulo",
    "@": "the grammar has no matrix product",
}


class _Token:
    __slots__ = ("kind", "text", "position")

    def __init__(self, kind: str, text: str, position: int) -> None:
        self.kind = kind
        self.text = text
        self.position = position


def _shorten(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Parser:
    """Recursive descent over the token list; every method returns (sympy value, is_boolean)."""

    def __init__(self, text: str, variables: Sequence[str], division_epsilon: float, *,
                 whole_sums: bool = False) -> None:
        self.text = text
        # Build each sum (product) in one sympy.Add (Mul) instead of term by term: O(n log n)
        # rather than O(n^2) for the hundreds of terms of a network's equivalent equation. The
        # expression is the same but for the float rounding of like terms' coefficients, which
        # sympy then adds in another order; so only counting nodes uses it.
        self.whole_sums = whole_sums
        self.variables = {name: variable_symbol(name) for name in variables}
        self.variable_list = tuple(variables)
        self.divide = protected_division(division_epsilon)
        self.tokens = self._tokenize(text)
        self.index = 0
        self.depth = 0
        # Nodes of the text as written, by complexity-table key ("+", "variable", ...).
        self.counts: Counter[str] = Counter()

    # ---- errors and tokens

    def error(self, problem: str, position: int, hint: str = "") -> ValueError:
        message = f"invalid expression {_shorten(self.text)!r}: {problem} at position {position}"
        return ValueError(message + (f"; {hint}." if hint else "."))

    def _tokenize(self, text: str) -> list[_Token]:
        # Bad characters become "invalid" tokens, raised when the parser reaches them, so the
        # first offending token in reading order is the one reported.
        tokens = []
        position = 0
        while position < len(text):
            match = _TOKEN_PATTERN.match(text, position)
            if match is None:
                tokens.append(_Token("invalid", text[position], position))
                position += 1
                continue
            if match.lastgroup != "space":
                tokens.append(_Token(match.lastgroup or "invalid", match.group(), position))
            position = match.end()
        tokens.append(_Token("end", "", len(text)))
        return tokens

    def peek(self) -> _Token:
        token = self.tokens[self.index]
        if token.kind == "invalid":
            raise self.error(
                f"unexpected character {token.text!r}",
                token.position,
                _CHARACTER_HINTS.get(token.text, "allowed are numbers, names, + - * / > < ( ) ,"),
            )
        if token.kind == "string":
            raise self.error(
                f"string literal {token.text!r} is not allowed", token.position,
                "an expression holds only numbers, variables and tanh, abs, if",
            )
        return token

    def advance(self) -> _Token:
        token = self.peek()
        self.index += 1
        return token

    def expect(self, text: str) -> _Token:
        token = self.peek()
        if token.text != text or token.kind not in ("operator",):
            found = "the end of the expression" if token.kind == "end" else repr(token.text)
            raise self.error(f"expected {text!r} but found {found}", token.position)
        return self.advance()

    def nested(self, token: _Token) -> None:
        self.depth += 1
        if self.depth > _MAX_NESTING:
            raise self.error(f"expression nested deeper than {_MAX_NESTING} levels", token.position)

    # ---- type conversions between booleans and numbers

    @staticmethod
    def as_number(value: Any, is_boolean: bool) -> sympy.Expr:
        """A boolean used as a number is 1 or 0."""
        return ite(value, sympy.S.One, sympy.S.Zero) if is_boolean else value

    def as_boolean(self, value: Any, is_boolean: bool, token: _Token) -> sympy.Basic:
        if not is_boolean:
            raise self.error(
                "expected a boolean (a comparison, True, False, 'and', 'or') but found a number",
                token.position,
                "numbers are not booleans; compare them with '>' or '<'",
            )
        return value

    # ---- grammar

    def parse(self) -> sympy.Expr:
        if self.peek().kind == "end":
            raise self.error("empty expression", 0)
        value, is_boolean = self.or_expression()
        token = self.peek()
        if token.kind != "end":
            raise self.error(
                f"unexpected {token.text!r}", token.position,
                "expected an operator (+ - * / > < and or) or the end of the expression",
            )
        return self.as_number(value, is_boolean)

    def or_expression(self) -> tuple[Any, bool]:
        start = self.peek()
        value, is_boolean = self.and_expression()
        if not (self.peek().kind == "name" and self.peek().text == "or"):
            return value, is_boolean
        operands = [self.as_boolean(value, is_boolean, start)]
        while self.peek().kind == "name" and self.peek().text == "or":
            self.advance()
            self.counts["or"] += 1
            operand_token = self.peek()
            operand, operand_is_boolean = self.and_expression()
            operands.append(self.as_boolean(operand, operand_is_boolean, operand_token))
        return sympy.Or(*operands), True

    def and_expression(self) -> tuple[Any, bool]:
        start = self.peek()
        value, is_boolean = self.comparison()
        if not (self.peek().kind == "name" and self.peek().text == "and"):
            return value, is_boolean
        operands = [self.as_boolean(value, is_boolean, start)]
        while self.peek().kind == "name" and self.peek().text == "and":
            self.advance()
            self.counts["and"] += 1
            operand_token = self.peek()
            operand, operand_is_boolean = self.comparison()
            operands.append(self.as_boolean(operand, operand_is_boolean, operand_token))
        return sympy.And(*operands), True

    def comparison(self) -> tuple[Any, bool]:
        left, left_is_boolean = self.sum()
        token = self.peek()
        if token.kind != "operator" or token.text not in "<>":
            return left, left_is_boolean
        self.advance()
        self.counts[token.text] += 1
        right, right_is_boolean = self.sum()
        after = self.peek()
        if after.kind == "operator" and after.text in "<>":
            raise self.error(
                f"chained comparison {after.text!r}", after.position,
                "compare two sums at a time and join comparisons with 'and'",
            )
        left = self.as_number(left, left_is_boolean)
        right = self.as_number(right, right_is_boolean)
        relation = sympy.StrictGreaterThan if token.text == ">" else sympy.StrictLessThan
        return relation(left, right), True

    def sum(self) -> tuple[Any, bool]:
        value, is_boolean = self.term()
        terms: list[Any] = []
        while self.peek().kind == "operator" and self.peek().text in "+-":
            operator = self.advance().text
            self.counts[operator] += 1
            if not terms:
                terms.append(self.as_number(value, is_boolean))
            right, right_is_boolean = self.term()
            right = self.as_number(right, right_is_boolean)
            if self.whole_sums:
                terms.append(right if operator == "+" else -right)
            else:  # term by term, as written
                terms = [terms[0] + right if operator == "+" else terms[0] - right]
        return (sympy.Add(*terms), False) if terms else (value, is_boolean)

    def term(self) -> tuple[Any, bool]:
        value, is_boolean = self.unary()
        factors: list[Any] = []
        while self.peek().kind == "operator" and self.peek().text in "*/":
            operator = self.advance().text
            self.counts[operator] += 1
            if not factors:
                factors.append(self.as_number(value, is_boolean))
            right, right_is_boolean = self.unary()
            right = self.as_number(right, right_is_boolean)
            if operator == "*":
                factors = [*factors, right] if self.whole_sums else [factors[0] * right]
            else:
                factors = [self.divide(sympy.Mul(*factors), right)]
        if not factors:
            return value, is_boolean
        return (factors[0] if len(factors) == 1 else sympy.Mul(*factors)), False

    def unary(self) -> tuple[Any, bool]:
        token = self.peek()
        if token.kind == "operator" and token.text == "-":
            self.advance()
            self.nested(token)
            operand, is_boolean = self.unary()
            self.depth -= 1
            if not isinstance(operand, sympy.Number):  # -x is x times the constant -1
                self.counts["*"] += 1
                self.counts["constant"] += 1
            return -self.as_number(operand, is_boolean), False
        return self.atom()

    def atom(self) -> tuple[Any, bool]:
        token = self.advance()
        if token.kind == "number":
            self.counts["constant"] += 1
            return self.number(token), False
        if token.kind == "operator" and token.text == "(":
            self.nested(token)
            value = self.or_expression()
            self.expect(")")
            self.depth -= 1
            return value
        if token.kind == "name":
            return self.name(token)
        found = "end of the expression" if token.kind == "end" else repr(token.text)
        raise self.error(
            f"unexpected {found}", token.position,
            "expected a number, a variable, True, False, tanh(...), abs(...), if(...) or '('",
        )

    def number(self, token: _Token) -> sympy.Expr:
        value = float(token.text)
        if value in (float("inf"), float("-inf")):
            raise self.error(f"number {token.text!r} is out of float64 range", token.position)
        if any(character in token.text for character in ".eE"):
            return sympy.Float(value)
        return sympy.Integer(int(token.text))

    def name(self, token: _Token) -> tuple[Any, bool]:
        text = token.text
        if text == "True":
            self.counts["true"] += 1
            return sympy.true, True
        if text == "False":
            self.counts["false"] += 1
            return sympy.false, True
        is_call = self.peek().kind == "operator" and self.peek().text == "("
        if text in _FUNCTION_ARITY:
            if not is_call:
                raise self.error(f"function {text!r} must be called, as in {text}(...)", token.position)
            return self.call(token)
        if is_call:
            raise self.error(
                f"unknown function {text!r}", token.position,
                f"allowed functions: {', '.join(FUNCTION_NAMES)}",
            )
        if text in ("and", "or"):
            raise self.error(f"{text!r} needs a boolean on its left", token.position)
        if text not in self.variables:
            raise self.error(f"unknown name {text!r}", token.position, self.variable_hint())
        self.counts["variable"] += 1
        return self.variables[text], False

    def variable_hint(self) -> str:
        names = self.variable_list
        if not names:
            return "no variables are declared"
        listed = ", ".join(names[:12]) + (f", ... ({len(names)} in all)" if len(names) > 12 else "")
        return f"declared variables: {listed}"

    def call(self, token: _Token) -> tuple[Any, bool]:
        self.expect("(")
        self.nested(token)
        argument_tokens = [self.peek()]
        arguments = [self.or_expression()]
        while self.peek().kind == "operator" and self.peek().text == ",":
            self.advance()
            argument_tokens.append(self.peek())
            arguments.append(self.or_expression())
        self.expect(")")
        self.depth -= 1
        self.counts[token.text] += 1
        arity = _FUNCTION_ARITY[token.text]
        if len(arguments) != arity:
            raise self.error(
                f"{token.text}() takes {arity} argument{'s' if arity > 1 else ''}, "
                f"got {len(arguments)}",
                token.position,
            )
        if token.text == "if":
            (condition, condition_is_boolean), *branches = arguments
            condition = self.as_boolean(condition, condition_is_boolean, argument_tokens[0])
            if_true, if_false = (self.as_number(*branch) for branch in branches)
            return ite(condition, if_true, if_false), False
        argument = self.as_number(*arguments[0])
        if token.text == "tanh":
            return hyperbolic_tangent(argument), False
        return absolute(argument), False


def parse_expression(
    text: str,
    variables: Sequence[str],
    *,
    division_epsilon: float = DEFAULT_DIVISION_EPSILON,
) -> sympy.Expr:
    """Parse one front-format expression into sympy; never evaluates the text.

    Args:
        text: the expression, e.g. ``"3.1*theta + if(rho > 0, 1, -1)"``.
        variables: the names the expression may use (with lag suffixes when history > 0;
            see :func:`lagged_variable_names`).
        division_epsilon: threshold of the protected division ``/``.

    Returns:
        A number-valued sympy expression; a boolean expression is returned as
        ``ite(condition, 1, 0)``, since a boolean used as a number is 1 or 0.

    Raises:
        ValueError: for anything outside the grammar, naming the offending token and its
            position.
        TypeError: if ``text`` is not a string.
    """
    return _parse(_checked_parser(text, variables, division_epsilon))


def node_counts(
    text: str,
    variables: Sequence[str],
    *,
    division_epsilon: float = DEFAULT_DIVISION_EPSILON,
) -> Counter[str]:
    """How often each complexity-table key occurs in ``text`` as written.

    The keys are those of the complexity table (``"+"``, ``"-"``, ``"*"``, ``"/"``, ``"and"``,
    ``"or"``, ``">"``, ``"<"``, ``"tanh"``, ``"abs"``, ``"if"``, ``"variable"``,
    ``"constant"``, ``"true"``, ``"false"``). A unary minus of a number is part of that
    number; of anything else it counts as a multiplication by the constant −1. Parentheses
    count nothing. Weighing these counts gives the complexity of exactly the printed text.

    Raises:
        ValueError, TypeError: as :func:`parse_expression`.
    """
    parser = _checked_parser(text, variables, division_epsilon, whole_sums=True)
    _parse(parser)
    return parser.counts


def _parse(parser: _Parser) -> sympy.Expr:
    try:
        return parser.parse()
    except RecursionError:
        raise ValueError(f"invalid expression {_shorten(parser.text)!r}: too deeply nested to parse.") from None


def _checked_parser(text: str, variables: Sequence[str], division_epsilon: float, *,
                    whole_sums: bool = False) -> _Parser:
    """A parser of ``text`` once the text's length and the variable names are checked."""
    if not isinstance(text, str):
        raise TypeError(f"an expression must be a string, got {type(text).__name__}: {text!r}.")
    if len(text) > _MAX_LENGTH:
        raise ValueError(f"expression is {len(text)} characters long; the limit is {_MAX_LENGTH}.")
    for name in variables:
        if not is_valid_variable_name(name):
            raise ValueError(
                f"variable name {name!r} cannot appear in an expression: names are identifiers "
                f"that are not keywords or one of {', '.join(sorted(RESERVED_WORDS))}."
            )
    return _Parser(text, variables, division_epsilon, whole_sums=whole_sums)

