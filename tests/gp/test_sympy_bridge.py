"""Tests for gprl.gp.sympy_bridge: trees to exact sympy expressions and back."""

from __future__ import annotations

import numpy as np
import pytest
import sympy
from gp_samples import PRIMITIVE_SET, VARIABLES, X, Y, inputs, random_trees, sympy_values, tree

from gprl.expressions import ite, pdiv, variable_symbol
from gprl.gp.individual import check_tree
from gprl.gp.primitive import Primitive
from gprl.gp.primitive_set import default_primitive_set
from gprl.gp.reference import evaluate_tree_numpy, outputs_match
from gprl.gp.sympy_bridge import simplified_text, sympy_to_tree, tree_to_sympy



@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("sub(x, x)", sympy.S.Zero),
        ("add(mul(2.0, x), mul(3.0, x))", 5 * X),
        ("div(x, y)", pdiv(X, Y)),
        ("div(x, 0.0)", sympy.S.One),
        ("div(x, 4.0)", X / 4),
        ("if_then_else(gt(x, y), x, tanh(y))", ite(X > Y, X, sympy.tanh(Y))),
        ("if_then_else(or_(false, lt(x, 1.5)), abs(x), y)",
         ite(X < sympy.Float(1.5), sympy.Abs(X), Y)),
    ],
    ids=["cancels", "collects", "pdiv", "pdiv-by-zero", "pdiv-by-number", "ite", "or-false"],
)
def test_tree_to_sympy_gives_the_exact_expression(text, expected):
    assert tree_to_sympy(tree(text), PRIMITIVE_SET) == expected


def test_tree_to_sympy_computes_what_the_tree_computes():
    rows = inputs(2, n=6)
    for candidate in random_trees(seed=3, count=40, max_depth=3):
        expr = tree_to_sympy(candidate, PRIMITIVE_SET)
        assert outputs_match(evaluate_tree_numpy(candidate, PRIMITIVE_SET, rows),
                             sympy_values(expr, rows), rtol=1e-9, atol=1e-9), str(candidate)


def test_sympy_to_tree_builds_valid_trees_computing_the_same():
    rows = inputs(4)
    mapped = 0
    for candidate in random_trees(seed=5, count=150):
        rebuilt = sympy_to_tree(tree_to_sympy(candidate, PRIMITIVE_SET), PRIMITIVE_SET)
        if rebuilt is None:
            continue
        mapped += 1
        check_tree(rebuilt, PRIMITIVE_SET)
        assert outputs_match(evaluate_tree_numpy(candidate, PRIMITIVE_SET, rows),
                             evaluate_tree_numpy(rebuilt, PRIMITIVE_SET, rows),
                             rtol=1e-6, atol=1e-9), (str(candidate), str(rebuilt))
    assert mapped >= 140


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        (X**3, "mul(x, mul(x, x))"),
        (-X, "mul(-1.0, x)"),
        (X - Y, "sub(x, y)"),
        (X / 4, "mul(0.25, x)"),
        (sympy.Rational(3, 2), "1.5"),
        (ite(sympy.And(X > 0, Y < 1), X, 2), "if_then_else(and_(gt(x, 0.0), lt(y, 1.0)), x, 2.0)"),
    ],
    ids=["power", "negation", "difference", "rational", "number", "ite-and"],
)
def test_sympy_to_tree_maps_sympy_forms_to_primitives(expr, expected):
    assert str(sympy_to_tree(expr, PRIMITIVE_SET)) == expected


@pytest.mark.parametrize(
    "expr",
    [1 / X, sympy.sqrt(X), sympy.sin(X), ite(X >= 1, X, Y), variable_symbol("w"),
     sympy.Float("inf") * X],
    ids=["true-division", "sqrt", "sin", "greater-equal", "unknown-variable", "infinite"],
)
def test_sympy_to_tree_returns_none_without_an_exact_form(expr):
    assert sympy_to_tree(expr, PRIMITIVE_SET) is None


def test_user_primitives_translate_both_ways():
    primitive_set = default_primitive_set(VARIABLES)
    import torch

    primitive_set.add_primitive(Primitive("sin", (float,), float, np.sin, torch.sin,
                                          sympy.sin, 3))
    candidate = tree("add(sin(x), 1.0)", primitive_set)
    expr = tree_to_sympy(candidate, primitive_set)
    assert expr == sympy.sin(X) + 1
    rebuilt = sympy_to_tree(expr, primitive_set)
    assert str(rebuilt) in ("add(1.0, sin(x))", "add(sin(x), 1.0)")
    rows = inputs(6)
    np.testing.assert_allclose(evaluate_tree_numpy(candidate, primitive_set, rows),
                               np.sin(rows[:, 0]) + 1)



def test_simplified_text_prints_the_folded_sympy_form():
    assert simplified_text(tree("add(sub(x, x), mul(y, add(1.0, 2.0)))"), PRIMITIVE_SET) == "3*y"
    assert simplified_text(tree("div(x, if_then_else(gt(y, 0.5), v, 2.0))"), PRIMITIVE_SET) \
        == "x / if(y > 0.5, v, 2)"
