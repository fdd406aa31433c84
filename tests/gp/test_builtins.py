"""Tests for gprl.gp.builtins: the built-in primitives' semantics and their three forms."""

from __future__ import annotations

import numpy as np
import pytest

from gprl.gp.builtins import BUILTIN_PRIMITIVE_NAMES, builtin_primitives
from gprl.gp.primitive import check_counterparts
from gprl.gp.primitive_set import default_primitive_set

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")


@pytest.mark.parametrize(
    ("numerator", "denominator", "expected"),
    [(3.0, 2.0, 1.5), (3.0, 0.0, 1.0), (3.0, 1e-7, 1.0), (3.0, -1e-7, 1.0), (-4.0, -2.0, 2.0)],
    ids=["ordinary", "zero", "tiny-positive", "tiny-negative", "negative"],
)
def test_protected_division_returns_one_for_tiny_denominators(numerator, denominator, expected):
    divide = builtin_primitives()["div"]
    result = divide.numpy(np.array([numerator]), np.array([denominator]))
    assert result[0] == pytest.approx(expected)


def test_division_epsilon_is_configurable():
    primitive_set = default_primitive_set(VARIABLES, division_epsilon=0.5)
    divide = primitive_set.primitives["div"]
    assert divide.numpy(np.array([1.0]), np.array([0.4]))[0] == 1.0
    assert primitive_set.division_epsilon == 0.5


@pytest.mark.parametrize("name", BUILTIN_PRIMITIVE_NAMES)
def test_builtin_numpy_torch_and_sympy_forms_agree(name):
    pytest.importorskip("torch")
    check_counterparts(builtin_primitives()[name])
