"""Tests for gprl.gp.complexity: the paper's weights, editable tables, size limits."""

from __future__ import annotations

import re

import numpy as np
import pytest
import sympy

from gprl.gp.complexity import (
    text_complexity,
    ComplexityWeights,
    TreeLimits,
    individual_complexity,
    tree_complexity,
    within_limits,
)
from gprl.gp.individual import PolicyIndividual, tree_from_prefix_string
from gprl.gp.primitive import Primitive
from gprl.gp.primitive_set import default_primitive_set

PRIMITIVE_SET = default_primitive_set(("theta", "rho"))


def tree(text: str):
    return tree_from_prefix_string(text, PRIMITIVE_SET)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("theta", 1),
        ("1.5", 1),
        ("add(theta, 1.5)", 3),
        ("sub(theta, mul(rho, 2.0))", 5),
        ("div(theta, rho)", 4),
        ("tanh(theta)", 5),
        ("abs(sub(theta, rho))", 7),
        ("if_then_else(gt(theta, 0.0), theta, rho)", 13),
        ("if_then_else(and_(True, lt(theta, rho)), 1.0, 2.0)", 18),
        ("if_then_else(or_(False, gt(rho, theta)), 1.0, 2.0)", 18),
    ],
)
def test_complexity_of_hand_made_trees_matches_the_papers_table(text, expected):
    assert tree_complexity(tree(text)) == expected


def test_front_format_table_has_the_papers_defaults():
    table = ComplexityWeights().to_front_format()
    assert table == {"variable": 1, "constant": 1, "+": 1, "-": 1, "*": 1, "/": 2, "and": 4,
                     "or": 4, "tanh": 4, "abs": 4, "if": 5, ">": 4, "<": 4,
                     "true": 1, "false": 1}


def test_builtin_primitive_defaults_agree_with_the_table():
    weights = ComplexityWeights()
    for name, primitive in PRIMITIVE_SET.primitives.items():
        node = PRIMITIVE_SET.pset.mapping[name]
        assert weights.weight(node) == primitive.complexity, name


def test_weights_are_editable_per_run():
    weights = ComplexityWeights({">": 2, "constant": 3})
    assert tree_complexity(tree("if_then_else(gt(theta, 0.0), theta, rho)"), weights) == 13 - 2 + 2
    assert weights.to_front_format()[">"] == 2 and weights["<"] == 4


def test_individual_complexity_sums_over_action_trees():
    individual = PolicyIndividual([tree("add(theta, 1.5)"), tree("tanh(rho)")])
    assert individual_complexity(individual) == 3 + 5


def test_node_count_weights_count_nodes():
    assert tree_complexity(tree("if_then_else(gt(theta, 0.0), theta, rho)"),
                           ComplexityWeights.node_count()) == 6


def test_a_user_primitive_without_weight_is_reported():
    primitive_set = default_primitive_set(("theta",))
    primitive_set.add_primitive(Primitive("sin", (float,), float, np.sin, lambda a: a.sin(),
                                          sympy.sin, complexity=3))
    sine = tree_from_prefix_string("sin(theta)", primitive_set)
    with pytest.raises(ValueError, match=re.escape("no complexity weight for node 'sin'")):
        tree_complexity(sine)
    assert tree_complexity(sine, ComplexityWeights.for_primitive_set(primitive_set)) == 4


@pytest.mark.parametrize("value", [0, -1, float("inf"), "2", True])
def test_invalid_weights_are_refused(value):
    with pytest.raises(ValueError, match=re.escape(f"complexity weight for '+' must be a "
                                                   f"positive finite number, got {value!r}")):
        ComplexityWeights({"+": value})


@pytest.mark.parametrize(
    ("limits", "inside"),
    [(TreeLimits(), True), (TreeLimits(max_depth=1), False), (TreeLimits(max_nodes=4), False),
     (TreeLimits(max_complexity=12), False), (TreeLimits(max_depth=2, max_nodes=6,
                                                         max_complexity=13), True)],
    ids=["defaults", "depth", "nodes", "complexity", "exactly-at-limits"],
)
def test_within_limits_checks_depth_nodes_and_complexity(limits, inside):
    individual = PolicyIndividual([tree("if_then_else(gt(theta, 0.0), theta, rho)")])
    assert within_limits(individual, limits) is inside


def test_limits_for_nodes_and_complexity_are_for_the_whole_policy():
    individual = PolicyIndividual([tree("add(theta, rho)"), tree("add(theta, rho)")])
    assert within_limits(individual, TreeLimits(max_nodes=6, max_complexity=6))
    assert not within_limits(individual, TreeLimits(max_nodes=5))


def test_invalid_limits_are_refused():
    with pytest.raises(ValueError, match="max_nodes must be an int >= 1, got 0"):
        TreeLimits(max_nodes=0)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("theta", 1), ("-3.5", 1), ("-theta", 3), ("theta - 3", 3), ("3.1*theta + 0.4*rho", 7),
     # if 5, > 4, and 4, < 4, tanh 4, / 2, four variables and three numbers 1 each
     ("if(theta > 0 and rho < 1, tanh(theta / rho), -0.25)", 5 + 4 + 4 + 4 + 4 + 2 + 4 + 3),
     ("abs(-(theta))", 4 + 3), ("True", 1)],
    ids=["variable", "negative-number", "unary-minus", "difference", "linear", "if", "nested-minus", "boolean"],
)
def test_text_complexity_weighs_the_expression_as_printed(text, expected):
    assert text_complexity([text], ("theta", "rho")) == expected


def test_text_complexity_of_a_tree_printed_node_for_node_is_the_trees():
    from gprl.gp.individual import tree_to_text
    from gprl.gp.init import grow_tree

    primitive_set = default_primitive_set(("theta", "rho"))
    rng = np.random.default_rng(7)
    for _ in range(1000):
        random_tree = grow_tree(primitive_set, rng, int(rng.integers(1, 6)))
        text = tree_to_text(random_tree, primitive_set)
        assert text_complexity([text], primitive_set.variable_names) == tree_complexity(random_tree), text
