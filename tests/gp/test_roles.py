"""The role protocols: built-ins implement their roles, and the check names what a wrong object lacks."""

from __future__ import annotations

import re

import pytest

from gprl.gp import (
    ROLES,
    GaussianConstantMutation,
    GrowInitializer,
    MutationOperator,
    Reproduction,
    SelectionOperator,
    SubtreeCrossover,
    TournamentSelection,
    operator_problem,
)
from gprl.gp.cancellation import AutoCancellation

BUILT_INS = {
    "init": GrowInitializer,
    "selection": TournamentSelection,
    "crossover": SubtreeCrossover,
    "reproduction": Reproduction,
    "cancellation": AutoCancellation,
    "mutation": GaussianConstantMutation,
}


class ProposeOnly:
    def __call__(self, individual, rng):
        return []


class NotCallable:
    pass


class StaticImprovement:
    def __call__(self, individual, rng):
        return []

    @staticmethod
    def select_improvement(original, proposals):
        return original


class ClassImprovement(StaticImprovement):
    @classmethod
    def select_improvement(cls, original, proposals):
        return original


class ImprovementWithoutProposals(StaticImprovement):
    def select_improvement(self, original):
        return original


class ForgetsK:
    def __call__(self, population, rng):
        return list(population)


class VariadicSelection:
    def __call__(self, *arguments):
        return list(arguments[0])


def test_roles_are_the_loop_s_six():
    assert list(ROLES) == ["init", "selection", "crossover", "reproduction", "cancellation", "mutation"]


@pytest.mark.parametrize("role", list(BUILT_INS))
def test_every_built_in_implements_its_role(role):
    assert operator_problem(role, BUILT_INS[role]) is None


def test_built_in_instances_implement_their_protocols():
    assert isinstance(GaussianConstantMutation(3), MutationOperator)
    assert isinstance(TournamentSelection(3), SelectionOperator)
    assert operator_problem("mutation", GaussianConstantMutation(3)) is None


@pytest.mark.parametrize("candidate", [StaticImprovement, ClassImprovement, StaticImprovement()],
                         ids=["staticmethod", "classmethod", "instance"])
def test_select_improvement_may_be_any_kind_of_method(candidate):
    assert operator_problem("mutation", candidate) is None


def test_a_variadic_call_is_accepted():
    assert operator_problem("selection", VariadicSelection) is None
    assert operator_problem("selection", lambda population, k, rng: population[:k]) is None


@pytest.mark.parametrize(
    ("role", "candidate", "expected"),
    [
        ("mutation", ProposeOnly, "class ProposeOnly does not implement MutationOperator: it has no method "
                                  "select_improvement, but the loop calls mutation.select_improvement(original, proposals)."),
        ("mutation", ProposeOnly(), "does not implement MutationOperator: it has no method select_improvement"),
        ("mutation", ImprovementWithoutProposals, "select_improvement cannot be called as "
                                                  "mutation.select_improvement(original, proposals) (its signature is "
                                                  "(self, original)); the loop passes 2 positional argument(s)."),
        ("selection", NotCallable, "class NotCallable does not implement SelectionOperator: it is not callable, "
                                   "but the loop calls selection(population, k, rng)."),
        ("selection", NotCallable(), "does not implement SelectionOperator: it is not callable"),
        ("selection", ForgetsK, "class ForgetsK does not implement SelectionOperator: it cannot be called as "
                                "selection(population, k, rng) (its signature is (self, population, rng))"),
        ("init", lambda primitive_set, rng: None, "it cannot be called as init(primitive_set, rng, n_trees)"),
        ("mutation", TournamentSelection, "class TournamentSelection does not implement MutationOperator: it cannot "
                                          "be called as mutation(individual, rng)"),
        ("crossover", Reproduction, "class Reproduction does not implement CrossoverOperator: it cannot be called "
                                    "as crossover(parent1, parent2, rng)"),
        ("reproduction", SubtreeCrossover, "class SubtreeCrossover does not implement ReproductionOperator"),
        ("cancellation", 3, "3 does not implement CancellationOperator: it is not callable"),
    ],
    ids=["no-select-improvement", "instance-no-select-improvement", "select-improvement-arity", "class-not-callable",
         "instance-not-callable", "call-arity", "function-arity", "selection-as-mutation", "reproduction-as-crossover",
         "crossover-as-reproduction", "a-number"],
)
def test_an_object_that_does_not_implement_its_role_is_named_with_what_it_lacks(role, candidate, expected):
    problem = operator_problem(role, candidate)
    assert problem is not None and expected in problem, problem


def test_an_unknown_role_is_refused():
    with pytest.raises(ValueError, match=re.escape("unknown operator role 'mutaton'; roles are init, selection")):
        operator_problem("mutaton", GaussianConstantMutation)
