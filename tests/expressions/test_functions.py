"""Tests for gprl.expressions.functions: protected division and ite, exact by construction."""

from __future__ import annotations

import pickle

import pytest
import sympy

from gprl.expressions import ite, parse_expression, pdiv, protected_division, variable_symbol

VARIABLES = ("theta", "theta_dot", "rho")
THETA, THETA_DOT, RHO = (variable_symbol(name) for name in VARIABLES)


def test_protected_division_classes_are_shared_per_epsilon_and_pickle():
    assert protected_division(1e-6) is pdiv
    assert protected_division(epsilon=1e-3) is protected_division(0.001)
    custom = protected_division(1e-3)(THETA, RHO)
    assert pickle.loads(pickle.dumps(custom)) == custom
    assert pickle.loads(pickle.dumps(pdiv(THETA, RHO))) == pdiv(THETA, RHO)


def test_protected_division_resolves_numeric_denominators_exactly():
    assert pdiv(THETA, 4) == THETA / 4
    assert pdiv(THETA, sympy.Float(1e-7)) == 1
    assert pdiv(THETA, sympy.nan) == 1
    assert pdiv(3, sympy.tanh(1)) == 3 / sympy.tanh(1)


def test_ite_needs_a_boolean_condition():
    with pytest.raises(TypeError, match="boolean condition"):
        ite(THETA, 1, 2)
    assert ite(THETA > 0, RHO, RHO) == RHO


def test_a_variable_divided_by_itself_is_one_also_where_it_is_near_zero():
    # |x| > epsilon: x / x = 1; |x| <= epsilon: the protected value 1.
    assert parse_expression("69.5*rho - rho / rho", VARIABLES) == 69.5 * RHO - 1

