"""Tests for gprl.expressions.formatting: printed expressions parse back to themselves."""

from __future__ import annotations

import re

import numpy as np
import pytest
import sympy
from deap import gp
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from gprl.expressions import format_expression, ite, parse_expression, pdiv, variable_symbol
from gprl.gp.individual import tree_to_text
from gprl.gp.init import grow_tree
from gprl.gp.primitive_set import default_primitive_set
from gprl.gp.reference import evaluate_tree_numpy, outputs_match
from gprl.gp.sympy_bridge import sympy_to_tree, tree_to_sympy

VARIABLES = ("theta", "theta_dot", "rho")
THETA, THETA_DOT, RHO = (variable_symbol(name) for name in VARIABLES)


def parse(text: str) -> sympy.Expr:
    return parse_expression(text, VARIABLES)


@pytest.mark.parametrize(
    ("expr", "text"),
    [
        (sympy.Float(3.1) * THETA + sympy.Float(0.4) * THETA_DOT, "3.1*theta + 0.4*theta_dot"),
        (THETA - 2, "theta - 2"),
        (-THETA * RHO / 3, "-rho*theta/3"),
        (pdiv(THETA, RHO / 2), "theta / (rho/2)"),
        (2 * pdiv(-THETA, RHO), "2*(-theta / rho)"),
        (THETA**3, "theta*theta*theta"),
        (sympy.Mul(2, THETA + 1, RHO), "2*rho*(theta + 1)"),
        (ite(sympy.And(THETA > 0, RHO < 1), sympy.tanh(THETA), sympy.Abs(RHO)),
         "if(theta > 0 and rho < 1, tanh(theta), abs(rho))"),
        (sympy.Float(0.30000000000000004) * THETA, "0.30000000000000004*theta"),
        (sympy.Float(-1e-07), "-1e-07"),
    ],
    ids=["sum", "difference", "rational", "grouped-division", "negative-operand", "power",
         "coefficient-before-sum", "if", "float-repr", "exponent-notation"],
)
def test_printer_writes_the_front_format_and_parses_back(expr, text):
    assert format_expression(expr) == text
    assert parse(text) == expr


@pytest.mark.parametrize(
    ("expr", "message"),
    [
        (1 / THETA, "cannot be written in the front format: '/' there is protected division"),
        (sympy.sqrt(THETA), "cannot be written in the front format"),
        (ite(THETA >= 1, 1, 0), "GreaterThan"),
        (sympy.sin(THETA), "sin"),
        (sympy.nan * THETA + 1, "nan"),
    ],
    ids=["true-division", "square-root", "greater-equal", "sin", "nan"],
)
def test_printer_refuses_what_the_grammar_lacks(expr, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        format_expression(expr)


def test_nested_abs_of_a_scaled_variable_prints_and_parses_back_exactly():
    parsed = parse_expression("abs(abs(theta_dot / 15.0))", VARIABLES)
    assert parsed == sympy.Abs(THETA_DOT) / sympy.Float(15.0)  # one Abs, not two
    assert parse_expression(format_expression(parsed), VARIABLES) == parsed


PRIMITIVE_SET = default_primitive_set(VARIABLES)


def random_rows(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(scale=2.0, size=(100, len(VARIABLES)))
    return np.vstack([rows, np.zeros((1, len(VARIABLES))), np.ones((1, len(VARIABLES)))])


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), depth=st.integers(0, 5))
@example(seed=951, depth=3)  # abs(abs(x / c)): sympy had left a nested Abs behind
def test_round_trip_tree_text_parse_gives_the_same_numbers(seed, depth):
    rng = np.random.default_rng(seed)
    tree = grow_tree(PRIMITIVE_SET, rng, depth)
    rows = random_rows(seed % 997)
    assume(not compares_near_ties(tree, rows))
    expected = evaluate_tree_numpy(tree, PRIMITIVE_SET, rows)
    # Node for node (the genome's text form) and through sympy (the policy's text form).
    for text in (tree_to_text(tree, PRIMITIVE_SET),
                 format_expression(tree_to_sympy(tree, PRIMITIVE_SET))):
        parsed = parse(text)
        rebuilt = parse(format_expression(parsed))
        assert rebuilt == parsed, text  # printing a parsed expression is exact
        values = evaluate_expression(parsed, rows)
        assert outputs_match(expected, values, rtol=1e-9, atol=1e-9), (str(tree), text)


def compares_near_ties(tree: gp.PrimitiveTree, rows: np.ndarray) -> bool:
    """Whether a comparison's two sides differ only by rounding on some row.

    ``abs(q) > abs(r) + (q - abs(r))`` is ``abs(q) > q`` in exact algebra, but in floats
    the right side can land an ulp above or below ``q``: the parsed expression and the
    tree may then disagree without either being wrong.
    """
    for index, node in enumerate(tree):
        if node.name in ("gt", "lt"):
            left = tree.searchSubtree(index + 1)
            right = tree.searchSubtree(left.stop)
            a, b = (evaluate_tree_numpy(gp.PrimitiveTree(tree[part]), PRIMITIVE_SET, rows)
                    for part in (left, right))
            if np.any(np.isclose(a, b, rtol=1e-9, atol=1e-12) & (a != b)):
                return True
    return False


def evaluate_expression(expr: sympy.Expr, rows: np.ndarray) -> np.ndarray:
    """Evaluate through a tree of the same expression, independent of the policy module."""
    rebuilt = sympy_to_tree(expr, PRIMITIVE_SET)
    assert isinstance(rebuilt, gp.PrimitiveTree), expr
    return evaluate_tree_numpy(rebuilt, PRIMITIVE_SET, rows)
