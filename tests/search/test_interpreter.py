"""The batched torch interpreter agrees with a plain recursive numpy evaluation of each tree."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from deap import gp

from gprl.gp.init import GrowInitializer
from gprl.gp.primitive import Constant, Primitive
from gprl.gp.primitive_set import default_primitive_set
from gprl.gp.reference import evaluate_tree_numpy
from gprl.search.interpreter import compile_population

VARIABLES = ("theta", "theta_dot", "rho", "rho_dot")


@pytest.fixture(scope="module")
def primitive_set():
    return default_primitive_set(VARIABLES)


def random_tree(primitive_set, rng: np.random.Generator, max_depth: int = 6, kind: type = float):
    """A random typed tree (grow method) drawn with ``rng``; constants from U[-20, 20]."""
    nodes: list = []

    def grow(depth: int, kind: type) -> None:
        functions = primitive_set.functions(kind)
        if depth >= max_depth or not functions or (depth > 0 and rng.random() < 0.3):
            terminals = primitive_set.terminals(kind)
            terminal = terminals[rng.integers(len(terminals))]
            nodes.append(Constant.draw(rng, -20, 20) if terminal is Constant else terminal)
            return
        function = functions[rng.integers(len(functions))]
        nodes.append(function)
        for argument in function.args:
            grow(depth + 1, argument)

    grow(0, kind)
    return gp.PrimitiveTree(nodes)


def reference_evaluate(tree, primitive_set, inputs: np.ndarray) -> np.ndarray:
    """Recursive numpy evaluation of one tree on ``inputs`` (rows, variables)."""
    position = 0

    def visit():
        nonlocal position
        node = tree[position]
        position += 1
        if node.arity == 0:
            if node.name in primitive_set.variable_names:
                return inputs[:, primitive_set.variable_names.index(node.name)]
            value = {"true": True, "false": False}.get(node.name, node.value)
            return np.full(len(inputs), value, dtype=bool if isinstance(value, bool) else inputs.dtype)
        arguments = [visit() for _ in range(node.arity)]
        with np.errstate(all="ignore"):
            return primitive_set.primitives[node.name].numpy(*arguments).astype(
                bool if primitive_set.primitives[node.name].output_type is bool else inputs.dtype
            )

    result = visit()
    return np.broadcast_to(result, (len(inputs),)).astype(inputs.dtype)


def random_inputs(rng: np.random.Generator, n_rows: int, dtype=np.float64) -> np.ndarray:
    inputs = rng.normal(0.0, 2.0, size=(n_rows, len(VARIABLES)))
    inputs[rng.random(inputs.shape) < 0.1] = 0.0  # hit the protected division's guard
    return inputs.astype(dtype)


def test_float64_population_matches_reference_on_random_trees(primitive_set):
    rng = np.random.default_rng(0)
    trees = [random_tree(primitive_set, rng) for _ in range(300)]
    inputs = random_inputs(rng, 64)
    outputs = compile_population(trees, primitive_set, dtype=torch.float64).evaluate(torch.from_numpy(inputs))
    expected = np.stack([reference_evaluate(tree, primitive_set, inputs) for tree in trees])
    np.testing.assert_allclose(outputs.numpy(), expected, rtol=1e-12, atol=1e-12)


def test_population_matches_the_semantic_reference_evaluator(primitive_set):
    rng = np.random.default_rng(5)
    initializer = GrowInitializer(max_depth=6)
    trees = [initializer.tree(primitive_set, rng) for _ in range(200)]
    inputs = random_inputs(rng, 32)
    outputs = compile_population(trees, primitive_set, dtype=torch.float64).evaluate(torch.from_numpy(inputs))
    expected = np.stack([evaluate_tree_numpy(tree, primitive_set, inputs) for tree in trees])
    np.testing.assert_allclose(outputs.numpy(), expected, rtol=1e-12, atol=1e-12)


def test_float32_population_matches_float32_reference_within_1e_5(primitive_set):
    rng = np.random.default_rng(1)
    trees = [random_tree(primitive_set, rng, max_depth=5) for _ in range(300)]
    inputs = random_inputs(rng, 64, dtype=np.float32)
    outputs = compile_population(trees, primitive_set).evaluate(torch.from_numpy(inputs)).numpy()
    expected = np.stack([reference_evaluate(tree, primitive_set, inputs) for tree in trees])
    assert outputs.dtype == np.float32
    np.testing.assert_allclose(outputs, expected, rtol=1e-5, atol=1e-5)


def test_each_tree_reads_its_own_input_slab(primitive_set):
    rng = np.random.default_rng(2)
    trees = [random_tree(primitive_set, rng, max_depth=4) for _ in range(12)]
    slabs = np.stack([random_inputs(rng, 10) for _ in range(4)])  # 4 slabs, trees cycle over them
    input_index = np.arange(len(trees)) % 4
    population = compile_population(trees, primitive_set, input_index=input_index, dtype=torch.float64)
    outputs = population.evaluate(torch.from_numpy(slabs)).numpy()
    for tree_index, tree in enumerate(trees):
        expected = reference_evaluate(tree, primitive_set, slabs[input_index[tree_index]])
        np.testing.assert_allclose(outputs[tree_index], expected, rtol=1e-12)


def test_identical_trees_share_their_nodes(primitive_set):
    tree = gp.PrimitiveTree.from_string("add(mul(theta, rho), mul(theta, rho))", primitive_set.pset)
    single = compile_population([tree], primitive_set, backend="torch")
    many = compile_population([tree] * 50, primitive_set, backend="torch")
    assert many.n_slots == single.n_slots == 4  # theta, rho, mul, add: the repeated mul once
    inputs = torch.tensor([[1.0, 0.0, 3.0, 0.0]])
    assert torch.equal(many.evaluate(inputs), torch.full((50, 1), 6.0))


def test_protected_division_returns_one_for_tiny_divisors(primitive_set):
    tree = gp.PrimitiveTree.from_string("div(theta, rho)", primitive_set.pset)
    inputs = torch.tensor([[5.0, 0.0, 0.0, 0.0], [5.0, 0.0, 1e-7, 0.0], [5.0, 0.0, 2.0, 0.0]])
    assert compile_population([tree], primitive_set).evaluate(inputs).tolist() == [[1.0, 1.0, 2.5]]


def test_boolean_nodes_drive_if_then_else(primitive_set):
    tree = gp.PrimitiveTree.from_string(
        "if_then_else(and_(gt(theta, rho), or_(false, true)), theta, rho)", primitive_set.pset
    )
    inputs = torch.tensor([[2.0, 0.0, 1.0, 0.0], [1.0, 0.0, 2.0, 0.0]])
    assert compile_population([tree], primitive_set).evaluate(inputs).tolist() == [[2.0, 2.0]]


def test_a_lone_terminal_is_a_valid_tree(primitive_set):
    trees = [gp.PrimitiveTree([primitive_set.pset.mapping["rho_dot"]]), gp.PrimitiveTree([Constant(-1.5)])]
    inputs = torch.tensor([[0.0, 0.0, 0.0, 4.0]])
    assert compile_population(trees, primitive_set).evaluate(inputs).tolist() == [[4.0], [-1.5]]


def test_chunked_evaluation_matches_one_pass(primitive_set):
    rng = np.random.default_rng(3)
    trees = [random_tree(primitive_set, rng, max_depth=4) for _ in range(20)]
    inputs = torch.from_numpy(random_inputs(rng, 100, dtype=np.float32))
    population = compile_population(trees, primitive_set, backend="torch")
    whole = population.evaluate(inputs)
    assert torch.equal(population.evaluate(inputs, max_elements=population.n_slots * 7), whole)


def test_user_primitives_use_their_torch_form():
    primitive_set = default_primitive_set(("x",))
    primitive_set.add_primitive(
        Primitive("square", (float,), float, np.square, torch.square, lambda a: a**2, complexity=2)
    )
    tree = gp.PrimitiveTree.from_string("square(add(x, x))", primitive_set.pset)
    assert compile_population([tree], primitive_set).evaluate(torch.tensor([[3.0]])).tolist() == [[36.0]]


def test_wrong_input_shape_names_the_expected_shape(primitive_set):
    tree = gp.PrimitiveTree.from_string("add(theta, rho)", primitive_set.pset)
    population = compile_population([tree], primitive_set)
    with pytest.raises(ValueError, match=re.escape("inputs must have shape (1, n_rows, 4) or (n_rows, 4), got (5, 3)")):
        population.evaluate(torch.zeros(5, 3))


def test_unknown_variable_is_reported(primitive_set):
    other = default_primitive_set(("speed",))
    tree = gp.PrimitiveTree.from_string("add(speed, speed)", other.pset)
    with pytest.raises(ValueError, match="terminal 'speed'"):
        compile_population([tree], primitive_set)


def test_a_subset_evaluates_like_compiling_only_those_trees(primitive_set):
    rng = np.random.default_rng(4)
    trees = [random_tree(primitive_set, rng, max_depth=4) for _ in range(12)]
    slabs = torch.from_numpy(np.stack([random_inputs(rng, 10) for _ in range(6)]))
    population = compile_population(trees, primitive_set, input_index=np.arange(12) // 2, dtype=torch.float64)
    keep = [4, 1, 5]
    kept_trees = [trees[2 * group + offset] for group in keep for offset in (0, 1)]
    direct = compile_population(kept_trees, primitive_set, input_index=np.arange(6) // 2, dtype=torch.float64)
    subset = population.subset(keep)
    assert subset.n_slots < population.n_slots  # constants of dropped trees may stay
    assert torch.equal(subset.evaluate(slabs[keep]), direct.evaluate(slabs[keep]))
