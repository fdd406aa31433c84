"""Tests for gprl.policy.policy: one policy, the same actions in every form."""

from __future__ import annotations

import pickle
import re

import numpy as np
import pytest
import sympy
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gprl.expressions import ite, pdiv, protected_division, variable_symbol
from gprl.gp.individual import PolicyIndividual, tree_from_prefix_string
from gprl.gp.init import grow_tree
from gprl.gp.primitive_set import default_primitive_set
from gprl.gp.reference import evaluate_tree_numpy
from gprl.policy import Normalization, Policy

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")
PRIMITIVE_SET = default_primitive_set(VARIABLES)
LOW, HIGH = (-5.0, -2.0), (5.0, 2.0)


def observations(seed: int, n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(scale=3.0, size=(n, len(VARIABLES)))
    return np.vstack([rows, np.zeros((1, len(VARIABLES))), np.full((1, len(VARIABLES)), 1e-7)])


def tree_actions(individual, rows: np.ndarray) -> np.ndarray:
    """What the trees do, by the numpy reference, with the policy's output rules."""
    values = np.stack([evaluate_tree_numpy(tree, PRIMITIVE_SET, rows) for tree in individual],
                      axis=1)
    return np.clip(np.where(np.isfinite(values), values, 0.0), LOW, HIGH)


def sympy_actions(policy: Policy, rows: np.ndarray) -> np.ndarray:
    """The policy through sympy substitution: slow, independent of the compiled forms."""
    symbols = [variable_symbol(name) for name in policy.variable_names]
    result = []
    for row in rows:
        values = {symbol: sympy.Float(value) for symbol, value in zip(symbols, row)}
        result.append([float(expr.subs(values)) for expr in policy.expressions])
    values = np.array(result)
    return np.clip(np.where(np.isfinite(values), values, 0.0), LOW, HIGH)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_tree_sympy_numpy_and_torch_forms_take_the_same_actions(seed):
    rng = np.random.default_rng(seed)
    individual = PolicyIndividual(grow_tree(PRIMITIVE_SET, rng, int(rng.integers(0, 5)))
                                  for _ in range(2))
    policy = Policy.from_tree(individual, PRIMITIVE_SET, action_low=LOW, action_high=HIGH)
    rows = observations(seed % 1000)
    expected = tree_actions(individual, rows)
    np.testing.assert_allclose(policy(rows), expected, rtol=1e-7, atol=1e-9)
    np.testing.assert_array_equal(policy.to_numpy()(rows), policy(rows))
    torch_actions = policy.to_torch()(torch.as_tensor(rows)).numpy()
    np.testing.assert_allclose(torch_actions, policy(rows), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sympy_actions(policy, rows[:4]), policy(rows[:4]),
                               rtol=1e-9, atol=1e-12)


def test_text_form_gives_back_the_same_policy():
    rng = np.random.default_rng(3)
    for _ in range(30):
        individual = PolicyIndividual([grow_tree(PRIMITIVE_SET, rng, 4)])
        policy = Policy.from_tree(individual, PRIMITIVE_SET, action_low=-5, action_high=5)
        again = Policy.from_strings(str(policy), VARIABLES, action_low=-5, action_high=5)
        assert again == policy
        rows = observations(4)
        np.testing.assert_array_equal(again(rows), policy(rows))


def test_torch_form_keeps_float32_and_matches_within_float32_precision():
    policy = Policy.from_strings("tanh(2*theta - rho) + theta_dot / 3", VARIABLES,
                                 action_low=-1, action_high=1)
    rows = observations(5)
    actions = policy.to_torch()(torch.as_tensor(rows, dtype=torch.float32))
    assert actions.dtype == torch.float32 and actions.shape == (len(rows), 1)
    np.testing.assert_allclose(actions.numpy(), policy(rows), rtol=1e-5, atol=1e-6)


def test_actions_are_clipped_and_non_finite_values_applied_as_zero():
    policy = Policy.from_strings(["100*theta", "theta_dot"], VARIABLES, action_low=[-1, -2],
                                 action_high=[1, 2])
    rows = np.array([[0.5, np.inf, 0, 0], [-0.004, np.nan, 0, 0], [0.001, -3.0, 0, 0]])
    expected = [[1.0, 0.0], [-0.4, 0.0], [0.1, -2.0]]
    np.testing.assert_allclose(policy(rows), expected)
    np.testing.assert_allclose(policy.to_torch()(torch.as_tensor(rows)).numpy(), expected)


def test_protected_division_is_one_for_tiny_denominators_in_every_form():
    policy = Policy.from_strings("theta / rho", VARIABLES, action_low=-1e9, action_high=1e9)
    rows = np.array([[3.0, 0.0, 1e-7, 0.0], [3.0, 0.0, 0.0, 0.0], [3.0, 0.0, 2.0, 0.0]])
    np.testing.assert_allclose(policy(rows)[:, 0], [1.0, 1.0, 1.5])
    np.testing.assert_allclose(policy.to_torch()(torch.as_tensor(rows)).numpy()[:, 0],
                               [1.0, 1.0, 1.5])


def test_single_observation_gives_one_action_vector():
    policy = Policy.from_strings(["theta", "-theta"], VARIABLES, action_low=-1, action_high=1)
    assert policy(np.array([0.5, 0, 0, 0])).shape == (2,)
    np.testing.assert_allclose(policy(np.array([0.5, 0, 0, 0])), [0.5, -0.5])
    assert tuple(policy.to_torch()(torch.tensor([0.5, 0.0, 0.0, 0.0])).shape) == (2,)


def test_normalization_is_applied_per_base_variable():
    normalization = {"mean": {"theta": 1.0, "theta_dot": 0.0, "rho": 0.0, "rho_dot": 0.0},
                     "std": {"theta": 2.0, "theta_dot": 1.0, "rho": 1.0, "rho_dot": 1.0}}
    policy = Policy.from_strings("theta", VARIABLES, action_low=-10, action_high=10,
                                 normalization=normalization)
    rows = np.array([[5.0, 0, 0, 0], [1.0, 0, 0, 0]])
    np.testing.assert_allclose(policy(rows)[:, 0], [2.0, 0.0])
    np.testing.assert_allclose(policy.to_torch()(torch.as_tensor(rows)).numpy()[:, 0], [2.0, 0.0])
    assert policy.normalization == Normalization.from_dict(normalization)


def test_history_uses_lagged_inputs_and_accepts_windows():
    normalization = {"mean": {"h": 10.0, "v": 0.0}, "std": {"h": 2.0, "v": 1.0}}
    policy = Policy.from_strings("h_0 - h_2 + v_1", ("h", "v"), history=3, action_low=-100,
                                 action_high=100, normalization=normalization)
    assert policy.variable_names == ("h_0", "v_0", "h_1", "v_1", "h_2", "v_2")
    assert policy.base_variable_names == ("h", "v")
    windows = np.array([[[14.0, 1.0], [12.0, 3.0], [10.0, 5.0]]])  # (n, history, d), lag 0 first
    expected = (14.0 - 10) / 2 - (10.0 - 10) / 2 + 3.0
    np.testing.assert_allclose(policy(windows)[:, 0], [expected])
    np.testing.assert_allclose(policy(windows.reshape(1, -1))[:, 0], [expected])


def test_wrong_observation_shape_names_the_expected_columns():
    policy = Policy.from_strings("theta", VARIABLES, action_low=-1, action_high=1)
    with pytest.raises(ValueError, match=re.escape("observations must have shape (n, 4)")):
        policy(np.zeros((3, 2)))


def test_to_latex_and_str():
    single = Policy.from_strings("tanh(theta) + theta / rho", VARIABLES, action_low=-1,
                                 action_high=1)
    assert r"\tanh" in single.to_latex() and r"\frac{\theta}{\rho}" in single.to_latex()
    assert str(single) == "tanh(theta) + theta / rho"
    double = Policy.from_strings(["theta", "if(rho > 0, 1, -1)"], VARIABLES,
                                 action_low=[-1, -1], action_high=[1, 1],
                                 action_names=("force", "brake"))
    latex = double.to_latex()
    assert latex.startswith(r"\begin{aligned}") and r"\mathrm{brake} &=" in latex
    assert "cases" in latex
    assert str(double) == "theta; if(rho > 0, 1, -1)"


def test_policy_pickles_after_use():
    policy = Policy.from_strings("theta / rho + if(theta > 0, 1, 0)", VARIABLES,
                                 action_low=-3, action_high=3)
    rows = observations(6)
    before = policy(rows)
    restored = pickle.loads(pickle.dumps(policy))
    assert restored == policy
    np.testing.assert_array_equal(restored(rows), before)


def test_from_tree_folds_constants_and_uses_the_sets_epsilon():
    primitive_set = default_primitive_set(VARIABLES, division_epsilon=0.5)
    tree = tree_from_prefix_string("add(div(theta, 0.25), mul(2.0, 3.0))", primitive_set)
    policy = Policy.from_tree(tree, primitive_set, action_low=-10, action_high=10)
    assert policy.expressions == (sympy.Integer(7),)
    assert policy.division_epsilon == 0.5


@pytest.mark.parametrize(
    ("arguments", "error", "message"),
    [
        (dict(expressions=(variable_symbol("omega"),)), ValueError, "uses ['omega']"),
        (dict(action_low=(-1.0, -1.0)), ValueError, "action_low has 2 values"),
        (dict(action_low=(2.0,)), ValueError, "action_low must be <= action_high"),
        (dict(expressions=("theta",)), TypeError, "use Policy.from_strings"),
        (dict(expressions=(protected_division(1e-3)(variable_symbol("theta"),
                                                    variable_symbol("rho")),)),
         ValueError, "epsilon 0.001, but division_epsilon is 1e-06"),
        (dict(normalization={"mean": {"theta": 0.0}, "std": {"theta": 1.0}}), ValueError,
         "normalization lacks mean/std for ['theta_dot', 'rho', 'rho_dot']"),
        (dict(history=-1), ValueError, "history must be an int >= 0"),
    ],
    ids=["unknown-symbol", "bounds-length", "bounds-order", "string", "epsilon", "normalization",
         "history"],
)
def test_policy_validates_its_fields(arguments, error, message):
    fields = dict(expressions=(variable_symbol("theta"),), variable_names=VARIABLES,
                  action_low=(-1.0,), action_high=(1.0,))
    fields.update(arguments)
    with pytest.raises(error, match=re.escape(message)):
        Policy(**fields)


def test_from_strings_names_the_bad_expression():
    with pytest.raises(ValueError, match=re.escape("expression 1: invalid expression 'foo'")):
        Policy.from_strings(["theta", "foo"], VARIABLES, action_low=[-1, -1],
                            action_high=[1, 1])


def test_sympy_built_policies_use_canonical_symbols():
    plain = sympy.Symbol("theta")
    policy = Policy((2 * plain,), VARIABLES, (-1.0,), (1.0,))
    assert policy.expressions == (2 * variable_symbol("theta"),)
    assert policy == Policy.from_strings("2*theta", VARIABLES, action_low=-1, action_high=1)
    assert Policy((ite(variable_symbol("rho") > 0, pdiv(1, variable_symbol("theta")), 0),),
                  VARIABLES, (-1.0,), (1.0,))(np.array([1e-9, 0, 1, 0])) == pytest.approx([1.0])


def test_user_primitives_outside_the_grammar_still_compile():
    from gprl.gp.primitive import Primitive

    primitive_set = default_primitive_set(VARIABLES)
    primitive_set.add_primitive(Primitive("sin", (float,), float, np.sin, torch.sin,
                                          sympy.sin, 3))
    tree = tree_from_prefix_string("add(sin(theta), rho)", primitive_set)
    policy = Policy.from_tree(tree, primitive_set, action_low=-9, action_high=9)
    rows = observations(7)
    expected = np.clip(np.sin(rows[:, 0]) + rows[:, 2], -9, 9)
    np.testing.assert_allclose(policy(rows)[:, 0], expected)
    np.testing.assert_allclose(policy.to_torch()(torch.as_tensor(rows)).numpy()[:, 0], expected)
    assert str(policy) == "rho + sin(theta)"  # sympy's notation: the grammar has no sin
    with pytest.raises(ValueError, match="cannot be written in the front format"):
        policy.expression_strings


def test_predict_answers_like_stable_baselines3():
    policy = Policy.from_strings(["theta", "0 - rho"], ("theta", "rho"), action_low=[-1, -1], action_high=[1, 1])
    actions, state = policy.predict([0.5, 2.0])
    assert state is None
    np.testing.assert_array_equal(actions, [0.5, -1.0])
    batch, _ = policy.predict(np.array([[0.5, 2.0], [-0.2, 0.1]]), deterministic=True)
    np.testing.assert_array_equal(batch, [[0.5, -1.0], [-0.2, -0.1]])


def test_a_saved_policy_loads_back_equal_and_a_front_file_is_refused(tmp_path):
    normalization = {"mean": {"p": 50.0, "h": 30.0}, "std": {"p": 20.0, "h": 10.0}}
    policy = Policy.from_strings(["h_0 - 0.123456789*h_1", "p_1 / h_0"], ("p", "h"), history=2,
                                 action_low=[-1, -1], action_high=[1, 1], normalization=normalization,
                                 action_names=("dv", "dg"))
    path = policy.save(tmp_path / "policy.json", benchmark="gprl/IndustrialBenchmark-v0")
    assert Policy.load(path) == policy
    (tmp_path / "front.json").write_text(path.read_text().replace("gprl-policy/1", "gprl-front/1"))
    with pytest.raises(ValueError, match=re.escape("expected 'gprl-policy/1'")):
        Policy.load(tmp_path / "front.json")
