"""Filling the roles of a run: built-ins, names, classes built with the role's arguments, instances."""

from __future__ import annotations

import re

import numpy as np
import pytest

from gprl.exceptions import PluginError, UnknownNameError
from gprl.gp import (
    GaussianConstantMutation,
    GrowInitializer,
    Reproduction,
    SubtreeCrossover,
    TournamentSelection,
    TreeLimits,
    default_primitive_set,
)
from gprl.gp.cancellation import AutoCancellation
from gprl.search.operator_set import BUILT_IN_OPERATORS, build_operators, operator_for

PRIMITIVE_SET = default_primitive_set(("x", "v"))
LIMITS = TreeLimits(5, 100, 100)
ARGUMENTS = {
    "init": ((1, 5, 100, 100), {"complexity_weights": None}),
    "selection": ((3,), {}),
    "crossover": ((LIMITS,), {"complexity_weights": None}),
    "reproduction": ((), {}),
    "cancellation": ((PRIMITIVE_SET, np.zeros((2, 2))), {"complexity_weights": None, "limits": LIMITS}),
    "mutation": ((4,), {}),
}


class RecordingSelection(TournamentSelection):
    def __init__(self, size, *, extra=None):
        super().__init__(size)
        self.received = (size, extra)


class NoArguments:
    def __call__(self, population, k, rng):
        return list(population[:k])


def test_roles_not_named_get_the_paper_s_operators_built_with_the_run_s_settings():
    operators = build_operators(None, ARGUMENTS)
    expected = {"init": GrowInitializer, "selection": TournamentSelection, "crossover": SubtreeCrossover,
                "reproduction": Reproduction, "cancellation": AutoCancellation, "mutation": GaussianConstantMutation}
    assert BUILT_IN_OPERATORS == expected
    for role, cls in expected.items():
        assert type(getattr(operators, role)) is cls
    assert operators.selection.size == 3 and operators.mutation.n_copies == 4


def test_a_class_is_built_with_the_role_s_constructor_arguments():
    operators = build_operators({"selection": RecordingSelection}, ARGUMENTS)
    assert operators.selection.received == (3, None)


def test_an_instance_is_used_as_given():
    mutation = GaussianConstantMutation(7)
    assert build_operators({"mutation": mutation}, ARGUMENTS).mutation is mutation


def test_a_name_loads_the_registered_class():
    assert type(operator_for("mutation", "gaussian-constant-mutation", (2,), {})) is GaussianConstantMutation


def test_an_unknown_name_suggests_close_ones():
    with pytest.raises(UnknownNameError, match=re.escape("Did you mean 'tournament'?")):
        operator_for("selection", "turnament", (3,), {})


def test_a_registered_class_in_the_wrong_role_is_refused_naming_its_distribution():
    with pytest.raises(PluginError, match=re.escape(
        "operator 'tournament' from distribution 'gprl' (gprl.gp.operators:TournamentSelection) is invalid: "
        "class TournamentSelection does not implement MutationOperator"
    )):
        operator_for("mutation", "tournament", (2,), {})


def test_a_class_that_does_not_implement_its_role_is_refused():
    with pytest.raises(TypeError, match=re.escape(
        "operator for role 'mutation': class Reproduction does not implement MutationOperator"
    )):
        build_operators({"mutation": Reproduction}, ARGUMENTS)


def test_an_instance_that_does_not_implement_its_role_is_refused():
    with pytest.raises(TypeError, match=re.escape("operator for role 'mutation': ")) as error:
        build_operators({"mutation": TournamentSelection(3)}, ARGUMENTS)
    assert "cannot be called as mutation(individual, rng)" in str(error.value)


def test_a_class_that_cannot_take_the_role_s_arguments_is_refused_naming_the_call():
    with pytest.raises(TypeError, match=re.escape(
        "operator class NoArguments for role 'selection' cannot be built as cls(tournament_size)"
    )):
        build_operators({"selection": NoArguments}, ARGUMENTS)


def test_an_unknown_role_is_refused():
    with pytest.raises(ValueError, match=re.escape("unknown operator role(s) mutaton in operators=")):
        build_operators({"mutaton": "gaussian-constant-mutation"}, ARGUMENTS)
