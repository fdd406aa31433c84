"""Tests for gprl.gp.folding: constant folding is exact."""

from __future__ import annotations

import pytest
from gp_samples import PRIMITIVE_SET, inputs, random_trees, tree

from gprl.gp.folding import fold_constants
from gprl.gp.individual import check_tree
from gprl.gp.reference import evaluate_tree_numpy, outputs_match



@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("add(x, mul(2.0, 3.0))", "add(x, 6.0)"),
        ("if_then_else(gt(1.0, 2.0), x, y)", "y"),
        ("if_then_else(and_(true, gt(x, y)), v, v)", "v"),
        ("if_then_else(or_(gt(x, y), true), x, y)", "x"),
        ("mul(1.0, add(x, 0.0))", "x"),
        ("div(tanh(x), 1e-07)", "1.0"),
        ("div(x, 1.0)", "x"),
        ("sub(x, tanh(0.0))", "x"),
    ],
    ids=["arithmetic", "if-false", "same-branches", "or-true", "neutral", "tiny-denominator",
         "divide-by-one", "subtract-zero"],
)
def test_fold_constants(text, expected):
    assert str(fold_constants(tree(text), PRIMITIVE_SET)) == expected


def test_fold_constants_keeps_every_output_bit_for_bit():
    rows = inputs(7)
    for candidate in random_trees(seed=8, count=150):
        folded = fold_constants(candidate, PRIMITIVE_SET)
        check_tree(folded, PRIMITIVE_SET)
        assert len(folded) <= len(candidate)
        assert outputs_match(evaluate_tree_numpy(candidate, PRIMITIVE_SET, rows),
                             evaluate_tree_numpy(folded, PRIMITIVE_SET, rows), rtol=0, atol=0)

