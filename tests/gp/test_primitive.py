"""Tests for gprl.gp.primitive: constants, and the checks on a user's primitive."""

from __future__ import annotations

import pickle
import re

import numpy as np
import pytest
import sympy
from deap import gp
from gp_samples import sine

from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import default_primitive_set

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")


def test_constant_is_an_ephemeral_named_z_drawn_from_the_given_generator():
    first = Constant.draw(np.random.default_rng(3), -20, 20)
    second = Constant.draw(np.random.default_rng(3), -20, 20)
    assert first.name == "z" and first.ret is float and first.arity == 0
    assert isinstance(type(first), gp.MetaEphemeral)
    assert first.value == second.value and type(first.value) is float
    assert -20 <= first.value <= 20


def test_constant_value_is_a_python_float_so_prefix_strings_show_plain_numbers():
    tree = gp.PrimitiveTree([Constant(np.float64(1.5))])
    assert str(tree) == "1.5"


def test_trees_with_constants_pickle_and_keep_their_class():
    primitive_set = default_primitive_set(VARIABLES)
    tree = gp.PrimitiveTree([primitive_set.pset.mapping["add"],
                             primitive_set.pset.mapping["theta"], Constant(-2.5)])
    restored = pickle.loads(pickle.dumps(tree))
    assert isinstance(restored[2], Constant) and restored[2].value == -2.5
    assert str(restored) == "add(theta, -2.5)"


def test_user_primitive_with_wrong_arity_is_refused():
    with pytest.raises(TypeError, match=re.escape(
            "primitive 'sin': the numpy function cannot take 2 argument(s)")):
        sine(input_types=(float, float))


def test_user_primitive_with_infinite_output_on_zeros_is_refused():
    with pytest.raises(ValueError, match=re.escape(
            "primitive 'log': the numpy function gives non-finite output on zeros inputs")):
        sine(name="log", numpy=np.log, sympy=sympy.log)


def test_user_primitive_with_nan_on_negatives_is_refused():
    with pytest.raises(ValueError, match="non-finite output on negatives inputs"):
        sine(name="root", numpy=lambda a: np.sqrt(a) + 1.0, sympy=sympy.sqrt)


def test_user_primitive_without_sympy_counterpart_is_refused():
    with pytest.raises(ValueError, match=re.escape(
            "primitive 'sin': no sympy counterpart (sympy=None)")):
        sine(sympy=None)


def test_user_primitive_with_a_scalar_output_is_refused():
    with pytest.raises(ValueError, match="returned shape \\(\\) for inputs of shape \\(7,\\)"):
        sine(name="one", numpy=lambda a: 1.0)


def test_user_primitive_with_wrong_output_dtype_is_refused():
    with pytest.raises(TypeError, match="declared output_type bool but the numpy function "
                                        "returned dtype float64"):
        sine(name="positive", output_type=bool)


def test_user_primitive_with_unsupported_type_is_refused():
    with pytest.raises(TypeError, match="types must be float or bool, got <class 'int'>"):
        sine(input_types=(int,))


def test_user_primitive_whose_sympy_form_disagrees_is_refused():
    primitive_set = default_primitive_set(VARIABLES)
    with pytest.raises(ValueError, match="primitive 'sin': sympy form cos\\(x0\\) gives"):
        primitive_set.add_primitive(sine(sympy=sympy.cos))


def test_user_primitive_whose_torch_form_disagrees_is_refused():
    pytest.importorskip("torch")
    primitive_set = default_primitive_set(VARIABLES)
    with pytest.raises(ValueError, match="primitive 'sin': torch form gives"):
        primitive_set.add_primitive(sine(torch=lambda a: a.cos()))

