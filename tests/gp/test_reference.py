"""Tests for gprl.gp.reference: the numpy reference evaluator follows the contract."""

from __future__ import annotations

import numpy as np
import pytest
from gp_samples import PRIMITIVE_SET, VARIABLES, inputs, random_trees, tree

from gprl.gp.primitive import Constant
from gprl.gp.reference import evaluate_tree_numpy, outputs_match



@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("div(x, y)", [2.0 / 4.0, 1.0, 1.0]),
        ("if_then_else(gt(x, y), x, y)", [4.0, 5e-7, 3.0]),
        ("if_then_else(and_(lt(x, 2.5), true), 1.0, -1.0)", [1.0, 1.0, -1.0]),
        ("tanh(abs(sub(x, 3.0)))", list(np.tanh(np.abs(np.array([2.0, 1e-7, 3.0]) - 3.0)))),
    ],
    ids=["protected-division", "if-comparison", "and-true", "tanh-abs"],
)
def test_numpy_reference_follows_the_contract(text, expected):
    rows = np.array([[2.0, 4.0, 0.0], [1e-7, 5e-7, 0.0], [3.0, 0.0, 0.0]])
    np.testing.assert_allclose(evaluate_tree_numpy(tree(text), PRIMITIVE_SET, rows), expected)


def test_numpy_reference_divides_by_near_zero_as_one():
    rows = np.array([[5.0, 1e-6, 0.0], [5.0, -1e-6, 0.0], [5.0, 1.5e-6, 0.0], [5.0, np.nan, 0.0]])
    values = evaluate_tree_numpy(tree("div(x, y)"), PRIMITIVE_SET, rows)
    np.testing.assert_allclose(values, [1.0, 1.0, 5.0 / 1.5e-6, 1.0])


def test_numpy_reference_agrees_with_the_primitive_sets_numpy_forms():
    rows = inputs(1)
    for candidate in random_trees(seed=11, count=60):
        stack = []
        for node in reversed(candidate):
            if isinstance(node, Constant):
                stack.append(np.full(len(rows), node.value))
            elif node.name in ("true", "false"):
                stack.append(np.full(len(rows), node.name == "true"))
            elif node.arity == 0:
                stack.append(rows[:, VARIABLES.index(node.name)])
            else:
                arguments = [stack.pop() for _ in range(node.arity)]
                with np.errstate(all="ignore"):
                    stack.append(PRIMITIVE_SET.primitives[node.name].numpy(*arguments))
        expected = np.broadcast_to(stack[0], (len(rows),)).astype(float)
        assert outputs_match(expected, evaluate_tree_numpy(candidate, PRIMITIVE_SET, rows),
                             rtol=0, atol=0), str(candidate)


def test_numpy_reference_rejects_inputs_of_the_wrong_width():
    with pytest.raises(ValueError, match=r"shape \(n, 3\) with columns x, y, v"):
        evaluate_tree_numpy(tree("x"), PRIMITIVE_SET, np.zeros((4, 2)))

