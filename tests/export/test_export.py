"""Exported code computes the policy's actions: Python bit for bit, C compiled and run, ST parsed and run.

Each export is checked against :meth:`Policy.__call__` on random and edge-case observations,
for hand-made policies that use every operation (protected division at its threshold,
if/and/or/not, every function, normalisation, clipping, NaN), the committed fronts
(cart-pole; the Industrial Benchmark's 3 lagged equations) and random trees from the
grow initialiser; the hand-made ones are also checked against sympy's own evaluation.
"""

from __future__ import annotations

import ctypes
import importlib.util
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy

from gprl import Policy, load_front
from gprl.cli.main import main
from gprl.expressions import ProtectedDivision, ite, variable_symbol
from gprl.export import export_policy
from gprl.gp.init import grow_tree
from gprl.gp.primitive_set import default_primitive_set
from st_runner import FunctionBlock

ROOT = Path(__file__).resolve().parents[2]
FRONTS = [ROOT / "results/cart-pole/run-seed0/front.json", ROOT / "results/industrial-benchmark/run-seed0/front.json"]
COMPILER = shutil.which("cc") or shutil.which("gcc")
X, V, W = (variable_symbol(name) for name in ("x", "v", "w"))


def _pdiv(a, b):
    from gprl.expressions import protected_division

    return protected_division(1e-6)(a, b)


def hand_made() -> list[Policy]:
    """Every operation an exporter prints, with normalisation, two actions and clip bounds."""
    first = (ite(sympy.And(X > 0.1, sympy.Not(V < -0.5)), sympy.tanh(2.5 * X + V), _pdiv(sympy.Abs(X), V - 0.5))
             + X ** 3 - 4.0 * X ** 2 + sympy.sqrt(sympy.Abs(W)) + sympy.sign(V) * sympy.atan(W))
    second = sympy.sin(X) * sympy.cos(V) + sympy.exp(-W) - sympy.log(X) + ite(sympy.Or(X >= W, sympy.Eq(V, 0)), 1, -2)
    normalization = {"mean": {"x": 0.1, "v": 0.0, "w": 1.0}, "std": {"x": 2.0, "v": 1.0, "w": 3.0}}
    both = Policy((first, second), ("x", "v", "w"), (-1.0, -2.0), (1.0, 3.0), normalization=normalization)
    constant = Policy((sympy.Float(0.25),), ("x", "v", "w"), (-1.0,), (1.0,))  # no input read at all
    clashing = Policy.from_strings("int * var + t1 / (int - var)", ["int", "var", "t1"], action_low=-5, action_high=5)
    return [both, constant, clashing]


def front_policies() -> list[Policy]:
    return [entry.policy for path in FRONTS for entry in load_front(path)]


def grown(n: int = 12) -> list[Policy]:
    primitive_set = default_primitive_set(("x", "v", "w"))
    rng = np.random.default_rng(7)
    return [Policy.from_tree(grow_tree(primitive_set, rng, int(rng.integers(2, 7))), primitive_set,
                             action_low=-1.0, action_high=1.0) for _ in range(n)]


def observations(policy: Policy, n: int = 300, seed: int = 0) -> np.ndarray:
    """Random raw observations plus rows that put normalised inputs at 0, ±epsilon and the mean."""
    rng = np.random.default_rng(seed)
    mean, std = policy.input_mean_std
    rows = [mean + std * rng.normal(scale=2.0, size=(n, policy.n_inputs)), mean[None, :],
            mean + std * 1e-6, mean - std * 1e-6, mean + std * 0.5, np.zeros((1, policy.n_inputs))]
    return np.vstack([np.broadcast_to(row, (len(np.atleast_2d(row)), policy.n_inputs)) for row in rows])


POLICIES = hand_made() + front_policies() + grown()
IDS = [f"hand{i}" for i in range(3)] + [f"front{i}" for i in range(len(POLICIES) - 3 - 12)] + [f"grown{i}" for i in range(12)]


def load_python(source: str, path: Path):
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # our own generated file, in the test's temporary directory
    return module


@pytest.mark.parametrize("policy", POLICIES, ids=IDS)
def test_python_export_is_bit_identical(policy: Policy, tmp_path: Path) -> None:
    module = load_python(policy.to_python(), tmp_path / "exported_policy.py")
    states = observations(policy)
    assert np.array_equal(module.policy(states), policy(states))
    assert np.array_equal(module.policy(states[3]), policy(states[3]))  # one observation
    with pytest.raises(ValueError, match=f"shape \\({policy.n_inputs},\\)"):
        module.policy(np.zeros(policy.n_inputs + 1))


@pytest.mark.skipif(COMPILER is None, reason="no C compiler")
@pytest.mark.parametrize("policy", POLICIES, ids=IDS)
def test_c_export_compiles_and_matches(policy: Policy, tmp_path: Path) -> None:
    source = tmp_path / "policy.c"
    source.write_text(policy.to_c())
    library = tmp_path / "libpolicy.so"
    subprocess.run([COMPILER, "-std=c99", "-O2", "-Wall", "-Werror", "-shared", "-fPIC", "-o", str(library),
                    str(source), "-lm"], check=True, capture_output=True, text=True)
    function = ctypes.CDLL(str(library)).gprl_policy
    function.restype = None
    states = observations(policy)
    actions = np.empty((len(states), policy.n_actions))
    output = np.empty(policy.n_actions)
    for row, state in enumerate(np.ascontiguousarray(states)):
        function(state.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                 output.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        actions[row] = output
    np.testing.assert_allclose(actions, policy(states), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("policy", POLICIES, ids=IDS)
def test_structured_text_parses_and_matches(policy: Policy) -> None:
    block = FunctionBlock(policy.to_structured_text())
    assert block.name == "GPRL_POLICY"
    assert len(block.inputs) == policy.n_inputs and len(block.outputs) == policy.n_actions
    states = observations(policy, n=60)
    actions = np.array([list(block(**dict(zip(block.inputs, state))).values()) for state in states])
    np.testing.assert_allclose(actions, policy(states), rtol=1e-9, atol=1e-12)


def test_exports_keep_readable_names_and_replace_clashing_ones() -> None:
    readable = Policy.from_strings("theta_dot + 2 * theta", ["theta", "theta_dot"], action_low=-1, action_high=1)
    assert "theta_dot : LREAL" in readable.to_structured_text()
    assert "const double theta_dot = observation[1];" in readable.to_c()
    clashing = hand_made()[2]  # inputs int, var, t1: a keyword of both, of ST only, a temporary's name
    c_code, st_code = clashing.to_c(), clashing.to_structured_text()
    assert "const double input_0 = observation[0];" in c_code and "const double var = observation[1];" in c_code
    assert all(f"input_{i} : LREAL" in st_code for i in range(3))  # INT is an ST type, VAR a keyword


@pytest.mark.parametrize("policy", hand_made()[:1] + front_policies()[:4], ids=["hand0", *map(str, range(4))])
def test_the_policy_agrees_with_sympy_evaluation(policy: Policy) -> None:
    """The reference the exports match is the sympy form itself, evaluated by sympy."""
    states = observations(policy, n=15)[:15]
    mean, std = policy.input_mean_std
    symbols = [variable_symbol(name) for name in policy.variable_names]
    for state in states:
        values = dict(zip(symbols, ((state - mean) / std).tolist()))
        expected = []
        for expr, low, high in zip(policy.expressions, policy.action_low, policy.action_high):
            value = complex(expr.subs(values).evalf())
            value = value.real if value.imag == 0 and np.isfinite(value.real) else 0.0
            expected.append(min(max(value, low), high))
        np.testing.assert_allclose(policy(state), expected, rtol=1e-10, atol=1e-12)


def test_unexportable_input_is_refused_with_a_reason() -> None:
    policy = hand_made()[0]
    with pytest.raises(ValueError, match="unknown export target 'java'; choose one of python, c, st"):
        export_policy(policy, "java")
    with pytest.raises(ValueError, match="not a C identifier"):
        policy.to_c(name="2fast")
    with pytest.raises(ValueError, match="not a Structured Text identifier"):
        policy.to_structured_text(name="END_IF")
    gamma = Policy((sympy.gamma(X),), ("x", "v", "w"), (-1.0,), (1.0,))
    with pytest.raises(ValueError, match="cannot export gamma"):
        gamma.to_c()
    unbounded = Policy((X,), ("x", "v", "w"), (-np.inf,), (np.inf,))
    assert "INFINITY" in unbounded.to_c()
    with pytest.raises(ValueError, match="no literal for -inf"):
        unbounded.to_structured_text()


def test_cli_exports_an_entry_and_says_which(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    front = load_front(FRONTS[0])
    complexity = front.complexities[2]
    out = tmp_path / "policy.st"
    assert main(["export", str(FRONTS[0]), "--entry", f"{complexity:g}", "--to", "st", "-o", str(out)]) == 0
    assert f"complexity {complexity:g}" in capsys.readouterr().out
    text = out.read_text()
    assert f"complexity {complexity:g}" in text and "gprl/CartPole-v0" in text
    block = FunctionBlock(text)
    state = observations(front[complexity].policy, n=1)[0]
    assert list(block(**dict(zip(block.inputs, state))).values()) == pytest.approx(front[complexity].policy(state))
    assert main(["export", str(FRONTS[0]), "--entry", "999", "--to", "c"]) == 2
    assert "has no entry of complexity 999; its complexities are" in capsys.readouterr().err
    assert main(["export", str(FRONTS[0]), "--to", "python", "-o", str(FRONTS[0])]) == 2
    assert "is the front itself" in capsys.readouterr().err
