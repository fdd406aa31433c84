"""Tests for gprl.expressions.grammar: the front-format parser and what it refuses."""

from __future__ import annotations

import random
import re

import pytest
import sympy

from gprl.expressions import (
    ite,
    lagged_variable_names,
    parse_expression,
    pdiv,
    variable_symbol,
)
from gprl.expressions.grammar import DEFAULT_DIVISION_EPSILON, _checked_parser, _parse, node_counts

VARIABLES = ("theta", "theta_dot", "rho")
THETA, THETA_DOT, RHO = (variable_symbol(name) for name in VARIABLES)


def parse(text: str) -> sympy.Expr:
    return parse_expression(text, VARIABLES)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("3.1*theta + 0.4*theta_dot", sympy.Float(3.1) * THETA + sympy.Float(0.4) * THETA_DOT),
        ("theta - rho - 1", THETA - RHO - 1),
        ("-theta*rho", -THETA * RHO),
        ("theta / rho", pdiv(THETA, RHO)),
        ("theta / rho / 2", pdiv(THETA, RHO) / 2),
        ("theta / (rho / 2)", pdiv(THETA, RHO / 2)),
        ("theta / 0", sympy.S.One),
        ("if(theta > 0 and rho < 1 or theta < -1, tanh(theta), abs(rho))",
         ite(sympy.Or(sympy.And(THETA > 0, RHO < 1), THETA < -1), sympy.tanh(THETA),
             sympy.Abs(RHO))),
        ("(theta > 0)*2", 2 * ite(THETA > 0, 1, 0)),
        ("theta > rho", ite(THETA > RHO, 1, 0)),
        ("if(True, theta, rho)", THETA),
        ("1e-07*theta", sympy.Float(1e-07) * THETA),
        ("- - theta", THETA),
    ],
    ids=["linear", "left-associative", "unary-binds-tightest", "protected-division",
         "division-chain", "division-grouped", "divide-by-zero-is-one", "if-and-or",
         "boolean-as-number", "boolean-expression", "if-true", "exponent", "double-minus"],
)
def test_parser_builds_the_expression(text, expected):
    assert parse(text) == expected


def test_parser_uses_the_given_division_epsilon():
    assert parse_expression("theta / 0.25", VARIABLES, division_epsilon=0.5) == sympy.S.One
    assert parse_expression("theta / 0.75", VARIABLES, division_epsilon=0.5) == THETA / 0.75


def test_parser_accepts_lagged_names_with_history():
    names = lagged_variable_names(("h", "v"), 3)
    assert names == ("h_0", "v_0", "h_1", "v_1", "h_2", "v_2")
    assert parse_expression("h_0 - h_2", names) == variable_symbol("h_0") - variable_symbol("h_2")
    with pytest.raises(ValueError, match=re.escape("unknown name 'h' at position 0")):
        parse_expression("h + 1", names)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("__import__('os')", "unknown function '__import__' at position 0"),
        ("theta.real", "unexpected character '.' at position 5; attribute access"),
        ("foo(theta)", "unknown function 'foo' at position 0; allowed functions: tanh, abs, if"),
        ("'str'", "string literal \"'str'\" is not allowed at position 0"),
        ("theta + \"x\"", "string literal '\"x\"' is not allowed at position 8"),
        ("omega", "unknown name 'omega' at position 0; declared variables: theta, theta_dot, rho"),
        ("import", "unknown name 'import' at position 0"),
        ("__class__", "unknown name '__class__' at position 0"),
        ("theta ** 2", "unexpected '*' at position 7"),
        ("theta >= 1", "unexpected character '=' at position 7"),
        ("lambda: 0", "unexpected character ':' at position 6"),
        ("theta[0]", "unexpected character '[' at position 5"),
        ("tanh(theta, rho)", "tanh() takes 1 argument, got 2 at position 0"),
        ("tanh", "function 'tanh' must be called"),
        ("if(theta, 1, 2)", "expected a boolean"),
        ("theta and rho", "expected a boolean"),
        ("theta < rho < 1", "chained comparison '<' at position 12"),
        ("1e999", "number '1e999' is out of float64 range"),
        ("", "empty expression"),
        ("(theta", "expected ')' but found the end of the expression at position 6"),
        ("theta rho", "unexpected 'rho' at position 6"),
        ("theta +", "unexpected end of the expression at position 7"),
    ],
    ids=["dunder-import", "attribute", "other-function", "string", "string-later",
         "undeclared", "keyword", "dunder-name", "power", "greater-equal", "lambda",
         "indexing", "arity", "uncalled-function", "number-condition", "number-and",
         "chained", "overflow", "empty", "unclosed", "juxtaposed", "dangling-operator"],
)
def test_parser_refuses_text_outside_the_grammar(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse(text)


def test_parser_refuses_non_strings_and_bad_variable_names():
    with pytest.raises(TypeError, match="must be a string"):
        parse_expression(3.0, VARIABLES)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="variable name 'if' cannot appear"):
        parse_expression("x", ("x", "if"))


def test_parser_refuses_very_deep_nesting_with_a_clear_error():
    with pytest.raises(ValueError, match="nested deeper than"):
        parse("(" * 500 + "theta" + ")" * 500)


def _random_text(rng: random.Random, depth: int) -> str:
    """A random front-format expression: long sums and products, unary minus, calls."""
    if depth == 0 or rng.random() < 0.2:
        return rng.choice(["2", "0", "0.5", "-2", "1e16", "1.5e-3", *VARIABLES])
    kind = rng.random()
    if kind < 0.6:
        operators = "+-" if kind < 0.35 else "*/"
        parts = [_random_text(rng, depth - 1)]
        for _ in range(rng.randint(1, 5)):
            parts += [rng.choice(operators), _random_text(rng, depth - 1)]
        return " ".join(parts)
    if kind < 0.7:
        return f"-({_random_text(rng, depth - 1)})"
    if kind < 0.85:
        return f"{rng.choice(['tanh', 'abs'])}({_random_text(rng, depth - 1)})"
    return f"if({_random_text(rng, depth - 1)} > {_random_text(rng, depth - 1)}, theta, {_random_text(rng, depth - 1)})"


def test_node_counts_built_sum_by_sum_equal_the_counts_of_the_text_parsed_term_by_term():
    rng = random.Random(0)
    network_like = " + ".join(f"{rng.uniform(-1, 1)!r}*{rng.choice(VARIABLES)}" for _ in range(300))
    for text in [network_like, f"-({network_like}) - 1e16*rho + rho + 1e16*rho",
                 *(_random_text(rng, 4) for _ in range(300))]:
        as_written = _checked_parser(text, VARIABLES, DEFAULT_DIVISION_EPSILON)
        _parse(as_written)
        assert node_counts(text, VARIABLES) == as_written.counts, text
