"""Tests for gprl.gp.cache_key: equal keys exactly for trees that compute the same."""

from __future__ import annotations

import pickle
import time

import pytest
from deap import gp
from gp_samples import PRIMITIVE_SET, inputs, random_trees, tree

from gprl.gp.cache_key import SimplifiedKey, simplified_key
from gprl.gp.individual import PolicyIndividual
from gprl.gp.reference import evaluate_tree_numpy, outputs_match



@pytest.mark.parametrize(
    ("first", "second"),
    [
        ("add(x, y)", "add(y, x)"),
        ("sub(mul(2.0, x), x)", "x"),
        ("if_then_else(true, x, y)", "x"),
        ("mul(add(x, 1.0), x)", "add(mul(x, x), x)"),
        ("gt(x, y)", "lt(y, x)"),
        ("tanh(mul(-1.0, x))", "mul(-1.0, tanh(x))"),
        ("div(x, 2.0)", "mul(0.5, x)"),
        ("abs(abs(sub(y, x)))", "abs(sub(x, y))"),
    ],
    ids=["commutes", "cancels", "folds-if", "expands", "flips-comparison", "odd-tanh",
         "divides-by-number", "even-abs"],
)
def test_equivalent_trees_get_the_same_key(first, second):
    if first.startswith(("gt", "lt")):
        first, second = (f"if_then_else({t}, 1.0, 0.0)" for t in (first, second))
    assert simplified_key([tree(first)], PRIMITIVE_SET) == \
        simplified_key([tree(second)], PRIMITIVE_SET)


@pytest.mark.parametrize(
    ("first", "second"),
    [("x", "y"), ("div(x, y)", "div(y, x)"), ("sub(x, y)", "sub(y, x)"),
     ("if_then_else(gt(x, y), x, y)", "if_then_else(lt(x, y), x, y)"), ("tanh(x)", "abs(x)")],
    ids=["variables", "division", "subtraction", "comparison", "functions"],
)
def test_different_trees_get_different_keys(first, second):
    assert simplified_key([tree(first)], PRIMITIVE_SET) != \
        simplified_key([tree(second)], PRIMITIVE_SET)


def test_equal_keys_mean_equal_outputs():
    rows = inputs(13)
    groups: dict[str, list[gp.PrimitiveTree]] = {}
    for candidate in random_trees(seed=14, count=400, max_depth=3):
        groups.setdefault(simplified_key([candidate], PRIMITIVE_SET), []).append(candidate)
    assert sum(len(group) > 1 for group in groups.values()) > 10  # the test does merge trees
    for group in groups.values():
        reference = evaluate_tree_numpy(group[0], PRIMITIVE_SET, rows)
        for other in group[1:]:
            assert outputs_match(reference, evaluate_tree_numpy(other, PRIMITIVE_SET, rows),
                                 rtol=1e-6, atol=1e-9), (str(group[0]), str(other))


def test_keys_of_a_thousand_individuals_are_cheap():
    trees = random_trees(seed=15, count=2000, max_depth=5)
    population = [PolicyIndividual(trees[i:i + 2]) for i in range(0, 2000, 2)]
    start = time.perf_counter()
    keys = [simplified_key(member, PRIMITIVE_SET) for member in population]
    assert time.perf_counter() - start < 2.0
    assert all(" | " in key for key in keys)



def test_a_simplified_key_object_gives_the_keys_of_the_function_and_remembers_trees():
    trees = random_trees(seed=16, count=200, max_depth=4)
    population = [PolicyIndividual(trees[i:i + 2]) for i in range(0, 200, 2)]
    keys = SimplifiedKey(PRIMITIVE_SET)
    assert [keys(member) for member in population] == \
        [simplified_key(member, PRIMITIVE_SET) for member in population]
    assert [keys(member) for member in population] == \
        [simplified_key(member, PRIMITIVE_SET) for member in population]  # from the memo


def test_a_simplified_key_object_keeps_its_memo_bounded_and_out_of_pickles():
    keys = SimplifiedKey(PRIMITIVE_SET, memo_size=10)
    for candidate in random_trees(seed=17, count=50):
        keys([candidate])
        assert len(keys._memo) <= 11
    restored = pickle.loads(pickle.dumps(keys))
    assert restored._memo == {} and restored.memo_size == 10
    assert restored([tree("add(x, y)")]) == keys([tree("add(y, x)")])


def test_a_simplified_key_object_refuses_a_negative_memo_size():
    with pytest.raises(ValueError, match="memo_size must be an int >= 0, got -1"):
        SimplifiedKey(PRIMITIVE_SET, memo_size=-1)
