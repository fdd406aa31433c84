"""Tests for gprl.gp.init: the paper's grow initialisation, typed and within limits."""

from __future__ import annotations

import numpy as np
import pytest

from gprl.gp.complexity import individual_complexity
from gprl.gp.individual import check_tree
from gprl.gp.init import GrowInitializer, grow_tree
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import default_primitive_set

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")
PRIMITIVE_SET = default_primitive_set(VARIABLES)


@pytest.fixture(scope="module")
def population():
    rng = np.random.default_rng(0)
    initializer = GrowInitializer()
    return [initializer(PRIMITIVE_SET, rng) for _ in range(2000)]


def test_grow_respects_depth_nodes_and_complexity_limits(population):
    for individual in population:
        assert individual[0].height <= 5
        assert len(individual[0]) <= 100
        assert individual_complexity(individual) <= 100


def test_grow_draws_every_depth_and_a_broad_spread_of_sizes(population):
    depths = {individual[0].height for individual in population}
    sizes = {len(individual[0]) for individual in population}
    assert depths == {1, 2, 3, 4, 5}
    assert len(sizes) >= 8


def test_grown_trees_are_well_typed_and_unevaluated(population):
    for individual in population[:300]:
        check_tree(individual[0], PRIMITIVE_SET)
        assert not individual.fitness.valid


@pytest.mark.parametrize("depth", range(0, 7))
def test_a_tree_drawn_with_depth_d_has_depth_exactly_d(depth):
    rng = np.random.default_rng(depth)
    for _ in range(100):
        assert grow_tree(PRIMITIVE_SET, rng, depth).height == depth


def test_grow_is_reproducible_from_the_seed():
    initializer = GrowInitializer()
    rng_a, rng_b = np.random.default_rng(11), np.random.default_rng(11)
    assert [str(initializer(PRIMITIVE_SET, rng_a)[0]) for _ in range(50)] == \
        [str(initializer(PRIMITIVE_SET, rng_b)[0]) for _ in range(50)]


def test_generation_without_boolean_terminals_never_fails():
    primitive_set = default_primitive_set(VARIABLES, exclude=["true", "false"])
    rng = np.random.default_rng(1)
    for depth in range(0, 6):
        for _ in range(100):
            tree = grow_tree(primitive_set, rng, depth)
            check_tree(tree, primitive_set)
            assert tree.height == depth


def test_bool_subtrees_without_terminals_end_in_comparisons():
    primitive_set = default_primitive_set(VARIABLES, include=["if_then_else", "gt", "z"])
    rng = np.random.default_rng(2)
    for _ in range(300):
        tree = grow_tree(primitive_set, rng, int(rng.integers(0, 6)))
        check_tree(tree, primitive_set)
        assert all(node.ret is float for node in tree if node.arity == 0)


@pytest.mark.parametrize(
    "include",
    [[], ["z"], ["add"], ["tanh", "abs"], ["if_then_else", "gt"],
     ["if_then_else", "and_", "or_", "lt"], ["if_then_else", "true"], ["and_", "mul", "z"]],
    ids=lambda names: "+".join(names) or "variables-only",
)
def test_generation_works_with_any_subset_of_primitives(include):
    primitive_set = default_primitive_set(VARIABLES, include=include)
    rng = np.random.default_rng(3)
    initializer = GrowInitializer()
    for _ in range(200):
        individual = initializer(primitive_set, rng)
        check_tree(individual[0], primitive_set)


def test_constants_are_drawn_from_the_constant_range():
    primitive_set = default_primitive_set(VARIABLES, include=["add", "z"],
                                          constant_range=(2.0, 3.0))
    rng = np.random.default_rng(4)
    values = [node.value for _ in range(100) for node in grow_tree(primitive_set, rng, 3)
              if isinstance(node, Constant)]
    assert values and all(2.0 <= value <= 3.0 for value in values)


def test_constant_probability_controls_the_share_of_constant_leaves():
    initializer = GrowInitializer(constant_probability=1.0)
    individual = initializer(default_primitive_set(VARIABLES, include=["add", "z"]),
                             np.random.default_rng(5))
    assert all(isinstance(node, Constant) for node in individual[0] if node.arity == 0)


def test_one_tree_per_action_within_limits_for_the_whole_policy():
    rng = np.random.default_rng(6)
    initializer = GrowInitializer()
    for _ in range(50):
        individual = initializer(PRIMITIVE_SET, rng, n_trees=3)
        assert len(individual) == 3
        assert individual_complexity(individual) <= 100
        assert sum(len(tree) for tree in individual) <= 100


def test_limits_that_no_tree_meets_raise_with_advice():
    initializer = GrowInitializer(min_depth=3, max_depth=3, max_nodes=3, max_attempts=20)
    with pytest.raises(RuntimeError, match="lower max_depth or raise max_nodes"):
        initializer(PRIMITIVE_SET, np.random.default_rng(0))


def test_max_depth_below_min_depth_is_refused():
    with pytest.raises(ValueError, match="max_depth must be an int >= min_depth \\(3\\), got 2"):
        GrowInitializer(min_depth=3, max_depth=2)
