"""The paper's local-search choice: the best of the generation, and the best per complexity level."""

from __future__ import annotations

import pytest

from gprl.gp.elite import best_individuals, best_per_complexity
from gprl.gp.individual import PolicyIndividual, tree_from_prefix_string
from gprl.gp.primitive_set import default_primitive_set

PSET = default_primitive_set(["x", "y"])


def _individual(text: str, fitness: float) -> PolicyIndividual:
    individual = PolicyIndividual([tree_from_prefix_string(text, PSET)])
    individual.fitness.values = (fitness,)
    return individual


def test_best_individuals_are_the_fittest_distinct_ones():
    population = [_individual("x", -5.0), _individual("y", -1.0), _individual("y", -1.0), _individual("add(x, y)", -3.0)]
    chosen = best_individuals(population, 2)
    assert [str(individual[0]) for individual in chosen] == ["y", "add(x, y)"]
    assert chosen[0] is population[1]  # the individuals themselves: operators copy them


def test_best_individuals_repeat_the_ranking_when_the_population_is_too_small():
    population = [_individual("x", -5.0), _individual("y", -1.0)]
    assert [str(individual[0]) for individual in best_individuals(population, 5)] == ["y", "x", "y", "x", "y"]


def test_best_per_complexity_takes_every_level_best_before_any_second_best():
    population = [
        _individual("x", -9.0), _individual("y", -8.0),  # level 1: best -8
        _individual("add(x, y)", -2.0), _individual("sub(x, y)", -3.0),  # level 3: best -2
        _individual("add(x, mul(x, y))", -4.0),  # level 5: best -4
    ]
    complexities = [1, 1, 3, 3, 5]
    chosen = [str(individual[0]) for individual in best_per_complexity(population, complexities, 4)]
    # best levels first (3, then 5, then 1), then the second best of each level in that order
    assert chosen == ["add(x, y)", "add(x, mul(x, y))", "y", "sub(x, y)"]


def test_best_per_complexity_breaks_level_ties_towards_the_simpler_level():
    population = [_individual("add(x, y)", -1.0), _individual("x", -1.0)]
    chosen = best_per_complexity(population, [3, 1], 1)
    assert str(chosen[0][0]) == "x"


def test_best_per_complexity_refuses_mismatched_complexities():
    with pytest.raises(ValueError, match="2 complexities for 1 individuals"):
        best_per_complexity([_individual("x", 0.0)], [1, 1], 1)


def test_tree_identity_is_equal_exactly_when_the_prefix_strings_are():
    from gprl.gp.individual import tree_identity
    from gprl.gp.init import grow_tree
    import numpy as np

    rng = np.random.default_rng(5)
    trees = [grow_tree(PSET, rng, 4) for _ in range(300)]
    trees += [tree_from_prefix_string(text, PSET)
              for text in ("mul(x, 0.0)", "mul(x, -0.0)", "add(x, 1.5)", "add(x, 1.5)", "add(1.5, x)", "x")]
    for first in trees[-6:] + trees[:40]:
        for second in trees:
            assert (tree_identity(first) == tree_identity(second)) == (str(first) == str(second))
    # -0.0 and 0.0 are different trees (x * -0.0 is -0.0 for positive x), as their text says
    assert tree_identity(trees[-6]) != tree_identity(trees[-5])
