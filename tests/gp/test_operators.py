"""Tests for gprl.gp.operators: selection, crossover, constant mutation, copies."""

from __future__ import annotations

import numpy as np
import pytest

from gprl.gp.complexity import TreeLimits, within_limits
from gprl.gp.individual import PolicyIndividual, check_tree, tree_from_prefix_string
from gprl.gp.init import GrowInitializer
from gprl.gp.operators import (
    GaussianConstantMutation,
    NewRandom,
    Operator,
    Reproduction,
    SubtreeCrossover,
    TournamentSelection,
)
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import default_primitive_set

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")
PRIMITIVE_SET = default_primitive_set(VARIABLES)


def individual(*texts: str, fitness: float | None = None) -> PolicyIndividual:
    result = PolicyIndividual(tree_from_prefix_string(t, PRIMITIVE_SET) for t in texts)
    if fitness is not None:
        result.fitness.values = (fitness,)
    return result


def random_population(n: int, seed: int, n_trees: int = 1) -> list[PolicyIndividual]:
    rng = np.random.default_rng(seed)
    return [GrowInitializer()(PRIMITIVE_SET, rng, n_trees) for _ in range(n)]


def prefix(individual_: PolicyIndividual) -> list[str]:
    return [str(tree) for tree in individual_]


# ---------------------------------------------------------------------------- selection


def population_with_fitnesses(fitnesses):
    return [individual("theta", fitness=f) for f in fitnesses]


def test_tournament_returns_the_best_of_its_entrants():
    population = population_with_fitnesses(range(10))
    winners = [w.fitness.values[0] for w in TournamentSelection(size=3)(population, 4000, np.random.default_rng(0))]
    # DEAP draws entrants with replacement: fitness f wins with ((f+1)^3 - f^3) / 1000.
    assert winners.count(9) / len(winners) == pytest.approx(0.271, abs=0.03)
    assert winners.count(0) / len(winners) < 0.005


def test_a_large_tournament_almost_always_picks_the_best():
    population = population_with_fitnesses([3.0, -1.0, 7.0])
    winners = TournamentSelection(size=30)(population, 20, np.random.default_rng(1))
    assert all(w is population[2] for w in winners)


def test_tournament_is_reproducible_from_the_seed():
    population = population_with_fitnesses(np.random.default_rng(0).normal(size=30))
    select = TournamentSelection()
    first = select(population, 50, np.random.default_rng(5))
    second = select(population, 50, np.random.default_rng(5))
    assert [id(w) for w in first] == [id(w) for w in second]


def test_tournament_never_prefers_nan_fitness():
    population = population_with_fitnesses([float("nan"), -5.0])
    winners = TournamentSelection(size=30)(population, 10, np.random.default_rng(0))
    assert all(w is population[1] for w in winners)  # NaN wins only a tournament of itself alone


def test_deap_draws_follow_the_run_generator_and_leave_pythons_random_alone():
    import random

    population = population_with_fitnesses(np.random.default_rng(0).normal(size=30))
    random.seed(123)
    expected_next = random.random()
    random.seed(123)
    first = TournamentSelection()(population, 50, np.random.default_rng(5))
    assert random.random() == expected_next  # the caller's state of random is untouched
    random.seed(999)  # and a different global state changes nothing
    assert [id(w) for w in TournamentSelection()(population, 50, np.random.default_rng(5))] == [id(w) for w in first]


def test_tournament_refuses_unevaluated_individuals():
    with pytest.raises(ValueError, match="has no fitness; evaluate it first"):
        TournamentSelection()([individual("theta")], 1, np.random.default_rng(0))


# ---------------------------------------------------------------------------- crossover


def test_crossover_children_are_valid_typed_trees_within_limits():
    population = random_population(200, seed=1)
    crossover, rng = SubtreeCrossover(TreeLimits()), np.random.default_rng(2)
    for first, second in zip(population[::2], population[1::2]):
        for child in crossover(first, second, rng):
            check_tree(child[0], PRIMITIVE_SET)
            assert within_limits(child, crossover.limits)


def test_crossover_does_not_change_the_parents():
    first, second = random_population(2, seed=3)
    before = prefix(first), prefix(second)
    SubtreeCrossover()(first, second, np.random.default_rng(0))
    assert (prefix(first), prefix(second)) == before


def test_crossover_is_reproducible_from_the_seed():
    population = random_population(40, seed=4)
    crossover = SubtreeCrossover()

    def children(seed):
        rng = np.random.default_rng(seed)
        return [prefix(c) for a, b in zip(population[::2], population[1::2])
                for c in crossover(a, b, rng)]

    assert children(9) == children(9)
    assert children(9) != children(10)


def test_crossover_swaps_subtrees_of_the_same_type():
    first = individual("add(theta, rho)")
    second = individual("mul(theta_dot, rho_dot)")
    child1, child2 = SubtreeCrossover()(first, second, np.random.default_rng(0))
    assert len(child1[0]) == 3 and len(child2[0]) == 3
    assert prefix(child1) != prefix(first) and not child1.fitness.valid


def test_a_child_that_breaks_the_limits_is_replaced_by_its_parent():
    deep = individual("add(add(add(theta, theta), theta), theta)", fitness=1.0)
    shallow = individual("add(rho, rho)", fitness=2.0)
    crossover = SubtreeCrossover(TreeLimits(max_depth=3, max_nodes=7))
    rng = np.random.default_rng(0)
    for _ in range(50):
        for child, parent in zip(crossover(deep, shallow, rng), (deep, shallow)):
            assert within_limits(child, crossover.limits)
            if prefix(child) == prefix(parent):
                assert child.fitness.values == parent.fitness.values
                assert child is not parent


def test_crossover_changes_one_action_tree_of_multi_tree_policies():
    first, second = random_population(2, seed=5, n_trees=3)
    rng = np.random.default_rng(1)
    for _ in range(20):
        for child, parent in zip(SubtreeCrossover()(first, second, rng), (first, second)):
            changed = [str(a) != str(b) for a, b in zip(child, parent)]
            assert sum(changed) <= 1


def test_crossover_children_do_not_share_constant_nodes_with_parents():
    first = individual("add(theta, 1.5)")
    second = individual("mul(rho, -2.0)")
    child1, child2 = SubtreeCrossover()(first, second, np.random.default_rng(0))
    parent_constants = {id(n) for p in (first, second) for n in p[0] if isinstance(n, Constant)}
    child_constants = {id(n) for c in (child1, child2) for n in c[0] if isinstance(n, Constant)}
    assert not parent_constants & child_constants


# ---------------------------------------------------------------------------- mutation


def test_constant_mutation_changes_only_constants():
    original = individual("add(mul(10.0, theta), if_then_else(gt(rho, -5.0), rho_dot, 2.0))")
    copies = GaussianConstantMutation(n_copies=20).propose(original, np.random.default_rng(0))
    assert len(copies) == 20
    for copy in copies:
        assert len(copy[0]) == len(original[0])
        for new, old in zip(copy[0], original[0]):
            if isinstance(old, Constant):
                assert isinstance(new, Constant) and new.value != old.value
            else:
                assert new is old


def test_constant_mutation_has_the_paper_relative_spread():
    original = individual("add(mul(10.0, theta), -5.0)")
    copies = GaussianConstantMutation(n_copies=4000).propose(original, np.random.default_rng(1))
    values = np.array([[n.value for n in c[0] if isinstance(n, Constant)] for c in copies])
    assert values.mean(axis=0) == pytest.approx([10.0, -5.0], abs=0.05)
    assert values.std(axis=0) == pytest.approx([1.0, 0.5], rel=0.05)


def test_constant_mutation_never_changes_the_original():
    original = individual("add(mul(10.0, theta), -5.0)", fitness=3.0)
    original_constants = [n for n in original[0] if isinstance(n, Constant)]
    copies = GaussianConstantMutation(n_copies=5).propose(original, np.random.default_rng(2))
    for copy in copies:
        copy_constants = [n for n in copy[0] if isinstance(n, Constant)]
        assert not {id(n) for n in copy_constants} & {id(n) for n in original_constants}
        assert not copy.fitness.valid
    assert str(original[0]) == "add(mul(10.0, theta), -5.0)"
    assert original.fitness.values == (3.0,)


def test_constant_mutation_of_a_policy_without_constants_proposes_nothing():
    assert GaussianConstantMutation().propose(individual("theta"), np.random.default_rng(0)) == []


def test_select_improvement_keeps_the_original_unless_a_copy_is_better():
    original = individual("add(theta, 1.0)", fitness=5.0)
    worse, better, best = (individual("add(theta, 1.1)", fitness=f) for f in (4.0, 6.0, 7.0))
    select = GaussianConstantMutation.select_improvement
    assert select(original, [worse]) is original
    assert select(original, [worse, best, better]) is best
    assert select(original, []) is original


# ---------------------------------------------------------------------------- the others


def test_reproduction_copies_tree_and_fitness_independently():
    original = individual("add(theta, 1.0)", fitness=2.0)
    copy = Reproduction()(original, np.random.default_rng(0))
    assert prefix(copy) == prefix(original) and copy.fitness.values == (2.0,)
    assert copy is not original and copy[0] is not original[0]
    assert copy[0][2] is not original[0][2]


def test_new_random_draws_a_fresh_valid_policy():
    new = NewRandom(GrowInitializer(max_depth=3))(PRIMITIVE_SET, np.random.default_rng(0), 2)
    assert len(new) == 2 and all(tree.height <= 3 for tree in new)
    for tree in new:
        check_tree(tree, PRIMITIVE_SET)


def test_operators_are_subclassable_and_named():
    class Softer(GaussianConstantMutation):
        name = "softer-mutation"

        def __init__(self) -> None:
            super().__init__(n_copies=2, relative_sigma=0.01)

    names = {cls.name for cls in (TournamentSelection, SubtreeCrossover, Reproduction,
                                  GaussianConstantMutation, NewRandom, GrowInitializer, Softer)}
    assert len(names) == 7
    assert isinstance(Softer(), Operator) and isinstance(GrowInitializer(), Operator)
    assert len(Softer()(individual("add(theta, 1.0)"), np.random.default_rng(0))) == 2


def test_deep_copies_and_pickles_keep_trees_and_fitness_without_sharing_constants():
    import copy
    import pickle

    original = individual("add(theta, 1.5)", "mul(rho, -2.0)", fitness=4.0)
    for clone in (copy.deepcopy(original), pickle.loads(pickle.dumps(original))):
        assert prefix(clone) == prefix(original) and clone.fitness.values == (4.0,)
        assert clone[0][2] is not original[0][2] and isinstance(clone[0][2], Constant)
