"""Tests for gprl.gp.primitive_set: node names, subsets by name, completeness, user primitives."""

from __future__ import annotations

import pickle
import re

import pytest
from gp_samples import sine

from gprl.gp.builtins import BUILTIN_PRIMITIVE_NAMES
from gprl.gp.primitive_set import PolicyPrimitiveSet, default_primitive_set

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")


def test_default_set_uses_the_contract_node_names():
    primitive_set = default_primitive_set(VARIABLES)
    assert set(primitive_set.primitives) == set(BUILTIN_PRIMITIVE_NAMES)
    assert primitive_set.terminal_names() == (*VARIABLES, "true", "false", "z")
    assert {node.name for node in primitive_set.functions(bool)} == {"gt", "lt", "and_", "or_"}
    assert primitive_set.pset.ret is float


def test_variable_terminals_are_named_after_the_variables():
    primitive_set = default_primitive_set(VARIABLES)
    for index, name in enumerate(VARIABLES):
        node = primitive_set.pset.mapping[name]
        assert (node.name, node.value, node.arity) == (name, name, 0)
        assert primitive_set.variable_index(name) == index
        assert primitive_set.is_variable(node)


def test_boolean_terminals_hold_python_bools():
    primitive_set = default_primitive_set(VARIABLES)
    true, false = primitive_set.pset.mapping["true"], primitive_set.pset.mapping["false"]
    assert (true.name, true.value, true.ret) == ("true", True, bool)
    assert (false.name, false.value) == ("false", False)


def test_include_chooses_a_subset_by_node_name():
    primitive_set = default_primitive_set(VARIABLES, include=["add", "mul", "z"])
    assert set(primitive_set.primitives) == {"add", "mul"}
    assert primitive_set.has_constants and primitive_set.boolean_terminal_names == ()


def test_exclude_drops_nodes():
    primitive_set = default_primitive_set(VARIABLES, exclude=["true", "false", "div"])
    assert "div" not in primitive_set.primitives
    assert primitive_set.boolean_terminal_names == ()


def test_unknown_node_name_suggests_the_closest():
    with pytest.raises(ValueError, match=re.escape("unknown node 'and'. Did you mean 'and_'")):
        default_primitive_set(VARIABLES, include=["add", "and"])


def test_a_needed_type_that_cannot_be_completed_is_refused_at_construction():
    with pytest.raises(ValueError, match=r"no tree of type bool can be completed.*if_then_else"):
        default_primitive_set(VARIABLES, include=["add", "if_then_else", "and_"])


def test_bool_without_terminals_completes_at_depth_one():
    primitive_set = default_primitive_set(VARIABLES, exclude=["true", "false"])
    assert primitive_set.minimum_depth(bool) == 1
    assert not primitive_set.can_complete(bool, 0)
    assert primitive_set.feasible_heights(bool, 3) == (1, 2, 3)


def test_a_user_primitive_is_added_and_usable():
    primitive_set = default_primitive_set(VARIABLES)
    primitive_set.add_primitive(sine())
    assert primitive_set.primitives["sin"].complexity == 3
    assert "sin" in {node.name for node in primitive_set.functions(float)}


def test_user_primitive_cannot_reuse_a_taken_name():
    primitive_set = default_primitive_set(VARIABLES)
    with pytest.raises(ValueError, match="name 'theta' is already used"):
        primitive_set.add_primitive(sine(name="theta"))


@pytest.mark.parametrize("name", ["if", "z", "and", "True", "2x", "tanh"])
def test_variable_names_that_would_be_ambiguous_are_refused(name):
    with pytest.raises(ValueError, match=re.escape(repr(name))):
        PolicyPrimitiveSet(["theta", name])


def test_primitive_set_pickles_with_its_generation_tables():
    primitive_set = default_primitive_set(VARIABLES, exclude=["true"])
    restored = pickle.loads(pickle.dumps(primitive_set))
    assert restored.variable_names == VARIABLES
    assert restored.feasible_heights(bool, 2) == (0, 1, 2)
