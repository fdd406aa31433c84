"""Tests for gprl.gp.cancellation: auto-cancellation shrinks trees and keeps their actions."""

from __future__ import annotations

import numpy as np
import pytest
from deap import gp
from gp_samples import PRIMITIVE_SET, inputs, random_tree, random_trees, tree
from hypothesis import given, settings
from hypothesis import strategies as st

from gprl.gp.cancellation import AutoCancellation
from gprl.gp.complexity import tree_complexity
from gprl.gp.individual import PolicyIndividual, check_tree
from gprl.gp.reference import evaluate_tree_numpy, outputs_match



def cancellation() -> AutoCancellation:
    return AutoCancellation(PRIMITIVE_SET, inputs(9))


def individual(*texts: str, fitness: float | None = 1.5) -> PolicyIndividual:
    result = PolicyIndividual(tree(text) for text in texts)
    if fitness is not None:
        result.fitness.values = (fitness,)
    return result


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("sub(x, x)", "0.0"),
        ("mul(x, 1.0)", "x"),
        ("add(x, 0.0)", "x"),
        ("add(mul(2.0, x), mul(3.0, x))", "mul(5.0, x)"),
        ("sub(mul(x, add(y, 1.0)), mul(x, y))", "x"),
        ("add(tanh(x), sub(y, tanh(x)))", "y"),
        ("mul(add(x, y), 2.0)", "mul(add(x, y), 2.0)"),
        ("div(abs(v), abs(v))", "1.0"),
        ("sub(mul(2.0, x), div(y, y))", "sub(mul(2.0, x), 1.0)"),
    ],
    ids=["x-minus-x", "times-one", "plus-zero", "collect", "expand", "cancel-functions",
         "not-distributed", "self-division", "protected-self-division"],
)
def test_auto_cancellation_shrinks(text, expected):
    result = cancellation()(individual(text))
    assert str(result[0]) == expected


def test_auto_cancellation_keeps_fitness_and_leaves_the_input_alone():
    original = individual("sub(x, x)", "add(y, 0.0)", fitness=-3.0)
    result = cancellation()(original)
    assert [str(t) for t in original] == ["sub(x, x)", "add(y, 0.0)"]
    assert [str(t) for t in result] == ["0.0", "y"]
    assert result.fitness.values == (-3.0,)
    assert result is not original


def test_auto_cancellation_never_makes_a_tree_more_complex_or_taller():
    operator = cancellation()
    for candidate in random_trees(seed=12, count=120):
        simplified = operator.simplify_tree(candidate)
        assert tree_complexity(simplified) <= tree_complexity(candidate)
        assert simplified.height <= candidate.height


def test_auto_cancellation_rejects_a_rewrite_that_changes_outputs():
    # sympy would cancel 1e20 + x - 1e20 to x, but in float64 the tree gives 0 for small x.
    rows = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    operator = AutoCancellation(PRIMITIVE_SET, rows)
    candidate = tree("sub(add(mul(1e10, 1e10), x), mul(1e10, 1e10))")
    simplified = operator.simplify_tree(candidate)
    np.testing.assert_array_equal(evaluate_tree_numpy(simplified, PRIMITIVE_SET, rows),
                                  evaluate_tree_numpy(candidate, PRIMITIVE_SET, rows))
    assert str(simplified) != "x"


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_auto_cancellation_never_changes_actions_on_random_inputs(seed):
    rng = np.random.default_rng(seed)
    operator = AutoCancellation(PRIMITIVE_SET, inputs(seed % 1000, n=64))
    trees = [gp.PrimitiveTree(random_tree(rng, int(rng.integers(1, 5)))) for _ in range(3)]
    result = operator(PolicyIndividual(trees))
    fresh = inputs(seed % 1000 + 1, n=300)  # states the operator never saw
    for before, after in zip(trees, result):
        check_tree(after, PRIMITIVE_SET)
        assert outputs_match(evaluate_tree_numpy(before, PRIMITIVE_SET, fresh),
                             evaluate_tree_numpy(after, PRIMITIVE_SET, fresh),
                             rtol=1e-6, atol=1e-9), (str(before), str(after))


def test_auto_cancellation_validates_check_inputs():
    with pytest.raises(ValueError, match=r"check_inputs must have shape \(n >= 1, 3\)"):
        AutoCancellation(PRIMITIVE_SET, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        AutoCancellation(PRIMITIVE_SET, np.full((2, 3), np.nan))

