"""The program kernel computes every tree exactly as the torch node table does."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from deap import gp

from gprl.gp.primitive import Primitive
from gprl.gp.primitive_set import default_primitive_set
from gprl.search import programs
from gprl.search.program_kernels import stored_loss_kernel
from gprl.search.interpreter import compile_population
from gprl.search.program_compiler import ShapeMemo
from tests.search.test_interpreter import VARIABLES, random_inputs, random_tree

pytestmark = pytest.mark.skipif(not programs.available(), reason="the program kernel needs numba")

EDGE_VALUES = [0.0, -0.0, 1e-6, -1e-6, 9.999999e-7, 1.0000001e-6, np.inf, -np.inf, np.nan, 3e38, -3e38, 1e-45]


def _primitive_set_with_user_nodes():
    primitive_set = default_primitive_set(VARIABLES)
    primitive_set.add_primitive(Primitive("square", (float,), float, np.square, torch.square, lambda a: a**2, complexity=2))
    primitive_set.add_primitive(Primitive("positive", (float,), bool, lambda a: a > 0, lambda a: a > 0,
                                          lambda a: a > 0, complexity=2))
    return primitive_set


def _same(first: torch.Tensor, second: torch.Tensor) -> bool:
    """Bit for bit, except that any NaN equals any NaN (the rollout only asks whether a value is finite)."""
    return bool(((first.view(torch.int32) == second.view(torch.int32)) | (first.isnan() & second.isnan())).all())


def _inputs(rng, n_slabs: int, n_rows: int) -> torch.Tensor:
    slabs = np.stack([random_inputs(rng, n_rows, dtype=np.float32) for _ in range(n_slabs)])
    edges = np.asarray(EDGE_VALUES, dtype=np.float32)
    slabs[:, : len(edges)] = edges[rng.integers(len(edges), size=(n_slabs, len(edges), len(VARIABLES)))]
    return torch.from_numpy(slabs)


def test_programs_match_the_node_table_bit_for_bit_on_random_trees_and_edge_values():
    primitive_set = _primitive_set_with_user_nodes()
    rng = np.random.default_rng(0)
    trees = [random_tree(primitive_set, rng, max_depth=6) for _ in range(600)]
    groups = np.arange(len(trees)) // 3
    inputs = _inputs(rng, int(groups.max()) + 1, 40)
    table = compile_population(trees, primitive_set, input_index=groups, backend="torch")
    compiled = compile_population(trees, primitive_set, input_index=groups)
    assert isinstance(compiled, programs.TreePrograms)
    assert compiled.tables.n_externals > 0 and compiled.tables.n_levels > 2  # tanh, square, positive, nested
    assert _same(compiled.evaluate(inputs), table.evaluate(inputs))


def test_copies_that_differ_in_their_constants_share_a_shape_and_keep_their_own_constants():
    primitive_set = default_primitive_set(VARIABLES)
    trees = [gp.PrimitiveTree.from_string(f"tanh(add(mul(theta, {c}), div(rho, {c / 3})))", primitive_set.pset)
             for c in (0.5, 1.5, -2.0, 7.0)]
    inputs = torch.tensor([[1.0, 2.0, 3.0, 4.0], [-1.0, 0.0, 0.5, 2.0]])
    compiled = compile_population(trees, primitive_set)
    constants = [np.float32(c) for c in (0.5, 1.5, -2.0, 7.0)]
    expected = torch.stack([torch.tanh(inputs[:, 0] * c + inputs[:, 2] / np.float32(float(c) / 3)) for c in constants])
    assert _same(compiled.evaluate(inputs), compile_population(trees, primitive_set, backend="torch").evaluate(inputs))
    torch.testing.assert_close(compiled.evaluate(inputs), expected)


def test_subsets_of_subsets_match_the_node_table():
    primitive_set = _primitive_set_with_user_nodes()
    rng = np.random.default_rng(1)
    n_actions = 2
    trees = [random_tree(primitive_set, rng, max_depth=5) for _ in range(200 * n_actions)]
    groups = np.arange(len(trees)) // n_actions
    inputs = _inputs(rng, 200, 16)
    table = compile_population(trees, primitive_set, input_index=groups, backend="torch")
    compiled = compile_population(trees, primitive_set, input_index=groups)
    for size in (120, 50, 7):
        keep = np.sort(rng.choice(table.n_groups, size=size, replace=False))
        table, compiled, inputs = table.subset(keep), compiled.subset(keep), inputs[keep]
        assert compiled.n_trees == table.n_trees == size * n_actions
        assert _same(compiled.evaluate(inputs), table.evaluate(inputs))


def test_a_replaced_builtin_runs_its_own_torch_form_not_the_builtin():
    primitive_set = default_primitive_set(("x",), exclude=["add"])
    primitive_set.add_primitive(Primitive("add", (float, float), float, lambda a, b: a + 2 * b,
                                          lambda a, b: a + 2 * b, lambda a, b: a + 2 * b, complexity=1))
    tree = gp.PrimitiveTree.from_string("add(x, 1.5)", primitive_set.pset)
    assert compile_population([tree], primitive_set).evaluate(torch.tensor([[1.0]])).tolist() == [[4.0]]


def test_shapes_kept_from_earlier_calls_give_the_programs_a_fresh_compile_gives():
    primitive_set = _primitive_set_with_user_nodes()
    rng = np.random.default_rng(3)
    pool = [random_tree(primitive_set, rng, max_depth=5) for _ in range(300)]
    memo = ShapeMemo()
    for generation in range(4):  # overlapping shapes in new orders, external nodes first seen late
        trees = [pool[i] for i in rng.choice(len(pool), size=150)]
        groups = np.arange(len(trees)) // 2
        inputs = _inputs(rng, int(groups.max()) + 1, 24)
        kept = compile_population(trees, primitive_set, input_index=groups, shapes=memo)
        fresh = compile_population(trees, primitive_set, input_index=groups)
        assert _same(kept.evaluate(inputs), fresh.evaluate(inputs))
    assert memo.compiler(primitive_set, kept_codes(primitive_set))._shapes  # shapes were kept
    # another set with the same names (here a replaced add) never gets the first set's shapes
    replaced = default_primitive_set(("x",), exclude=["add"])
    replaced.add_primitive(Primitive("add", (float, float), float, lambda a, b: a + 2 * b,
                                     lambda a, b: a + 2 * b, lambda a, b: a + 2 * b, complexity=1))
    plain = default_primitive_set(("x",))
    tree = "add(x, 1.5)"
    for primitive_set_, expected in ((plain, 2.5), (replaced, 4.0), (plain, 2.5)):
        compiled = compile_population([gp.PrimitiveTree.from_string(tree, primitive_set_.pset)], primitive_set_,
                                      shapes=memo)
        assert compiled.evaluate(torch.tensor([[1.0]])).tolist() == [[expected]]


def kept_codes(primitive_set) -> dict[str, int]:
    from gprl.search.program_compiler import exact_operations

    return exact_operations(primitive_set.primitives)[0]


def test_the_programs_backend_refuses_what_it_cannot_run_exactly():
    primitive_set = default_primitive_set(VARIABLES)
    tree = gp.PrimitiveTree.from_string("add(theta, rho)", primitive_set.pset)
    with pytest.raises(ValueError, match="float32"):
        compile_population([tree], primitive_set, dtype=torch.float64, backend="programs")
    with pytest.raises(ValueError, match="backend must be one of"):
        compile_population([tree], primitive_set, backend="gpu")


def test_kernel_tanh_agrees_with_torch_to_a_few_ulp_and_changes_nothing_else():
    primitive_set = default_primitive_set(VARIABLES)
    rng = np.random.default_rng(5)
    trees = [random_tree(primitive_set, rng, max_depth=5) for _ in range(300)]
    inputs = torch.from_numpy(random_inputs(rng, 200, dtype=np.float32))
    exact = compile_population(trees, primitive_set, backend="torch").evaluate(inputs)
    kernel = compile_population(trees, primitive_set, kernel_tanh=True)
    assert kernel.tables.n_externals == 0  # every tanh ran in the kernel
    fast = kernel.evaluate(inputs)
    finite = torch.isfinite(exact) & (exact.abs() < 1e6)
    assert torch.equal(torch.isfinite(fast), torch.isfinite(exact))
    close = torch.isclose(fast[finite], exact[finite], rtol=1e-5, atol=1e-6)
    assert float(close.double().mean()) > 0.999  # the rest: ulps amplified by a division, or a comparison flipped
    no_tanh = [index for index, tree in enumerate(trees) if all(node.name != "tanh" for node in tree)]
    assert len(no_tanh) > 20 and _same(fast[no_tanh], exact[no_tanh])
    values = torch.linspace(-12, 12, 100_001).reshape(-1, 1).repeat(1, len(VARIABLES))
    from gprl.gp.individual import tree_from_prefix_string

    tree = tree_from_prefix_string(f"tanh({VARIABLES[0]})", primitive_set)
    single = compile_population([tree], primitive_set, kernel_tanh=True).evaluate(values)[0]
    assert float((single.double() - torch.tanh(values[:, 0].double())).abs().max()) < 4e-7


def test_each_slab_is_told_exactly_the_input_columns_its_trees_read_also_in_a_subset():
    primitive_set = _primitive_set_with_user_nodes()  # variables below external nodes are read too
    rng = np.random.default_rng(9)
    n_groups, n_outputs = 30, 3
    trees = [random_tree(primitive_set, rng, max_depth=5) for _ in range(n_groups * n_outputs)]
    compiled = compile_population(trees, primitive_set, input_index=np.repeat(np.arange(n_groups), n_outputs))
    names = list(VARIABLES)

    def read(group: int) -> list[int]:
        return sorted({names.index(node.name) for tree in trees[group * n_outputs: (group + 1) * n_outputs]
                       for node in tree if node.arity == 0 and node.name in names})

    offsets, columns = compiled.used_inputs_by_group()
    assert len(offsets) == n_groups + 1
    assert [columns[offsets[g]: offsets[g + 1]].tolist() for g in range(n_groups)] == [read(g) for g in range(n_groups)]
    kept = np.array([29, 4, 17])
    offsets, columns = compiled.subset(kept).used_inputs_by_group()
    assert [columns[offsets[j]: offsets[j + 1]].tolist() for j in range(len(kept))] == [read(g) for g in kept]


def test_constant_and_variable_operands_on_either_side_compute_as_the_node_table():
    """Leaves have no pass of their own: + - * / > < read a constant operand directly, other
    operations get it written out, and a column read by many leaves is loaded once per group."""
    primitive_set = default_primitive_set(VARIABLES)
    constants = ["0.0", "-0.0", "1e-07", "-1e-07", "1e-06", "2.5", "-3.0", "3e+38"]
    expressions = [f"{op}(theta, {c})" for op in ("add", "sub", "mul", "div") for c in constants]
    expressions += [f"{op}({c}, rho)" for op in ("add", "sub", "mul", "div") for c in constants]
    expressions += [f"if_then_else({op}(theta, {c}), {c}, rho)" for op in ("gt", "lt") for c in constants]
    expressions += [f"if_then_else({op}({c}, theta), theta, {c})" for op in ("gt", "lt") for c in constants]
    expressions += ["abs(-3.0)", "tanh(2.5)", "add(2.5, -3.0)", "div(1e-07, 0.0)", "2.5", "theta",
                    "if_then_else(and_(gt(theta, 1.0), true), theta, 2.0)", "if_then_else(or_(false, lt(rho, 0.0)), 1.0, rho)",
                    "mul(add(theta, theta), sub(theta, div(theta, rho)))", "if_then_else(true, theta, -3.0)"]
    trees = [gp.PrimitiveTree.from_string(text, primitive_set.pset) for text in expressions]
    rng = np.random.default_rng(3)
    groups = np.arange(len(trees)) % 4  # several groups: a column loaded for one is reloaded for the next
    inputs = _inputs(rng, 4, 30)
    table = compile_population(trees, primitive_set, input_index=groups, backend="torch")
    compiled = compile_population(trees, primitive_set, input_index=groups)
    assert isinstance(compiled, programs.TreePrograms)
    assert _same(compiled.evaluate(inputs), table.evaluate(inputs))


@pytest.mark.parametrize("absolute", [False, True])
def test_losses_added_in_the_kernel_equal_those_of_the_stored_outputs(absolute):
    """A regression error needs no outputs stored: the kernel's sums are those of a pass over them."""
    primitive_set = _primitive_set_with_user_nodes()  # user primitives: external nodes, several levels
    rng = np.random.default_rng(5)
    trees = [random_tree(primitive_set, rng, max_depth=5) for _ in range(300)]
    inputs = _inputs(rng, 1, 500)[0].numpy()
    targets = rng.normal(size=500)
    compiled = compile_population(trees, primitive_set, kernel_tanh=True)
    assert compiled.tables.n_externals > 0
    totals, finite = np.zeros(len(trees)), np.ones(len(trees), dtype=bool)
    for start in range(0, 500, 128):  # in chunks, as the regression fitness calls it
        compiled.add_losses(inputs[start:start + 128], targets[start:start + 128], low=-5.0, high=5.0,
                            absolute=absolute, totals=totals, finite=finite)
    outputs = compiled.evaluate(torch.from_numpy(inputs)).numpy()
    expected, expected_finite = np.zeros(len(trees)), np.ones(len(trees), dtype=bool)
    for start in range(0, 500, 128):  # the regression fitness's pass over stored outputs, chunk by chunk
        stored_loss_kernel()(np.ascontiguousarray(outputs[:, start:start + 128]), targets[start:start + 128],
                       np.float64(-5.0), np.float64(5.0), absolute, expected, expected_finite)
    assert np.array_equal(totals, expected, equal_nan=True) and np.array_equal(finite, expected_finite)
    reference = np.clip(outputs.astype(np.float64), -5.0, 5.0) - targets  # and both are the loss, summed
    reference = (np.abs(reference) if absolute else reference**2).sum(axis=1)
    np.testing.assert_allclose(totals[finite], reference[finite], rtol=1e-12)
    assert np.array_equal(finite, np.isfinite(outputs).all(axis=1))
    assert not finite.all() and finite.any()


def test_a_tree_the_kernel_computes_whole_gets_the_tables_of_the_general_split():
    import dataclasses

    from gprl.search.program_compiler import _ShapeCompiler, exact_operations

    primitive_set = default_primitive_set(VARIABLES)
    for kernel_tanh in (True, False):  # without it, tanh is an external node: the general path
        codes, _ = exact_operations(primitive_set.primitives, kernel_tanh=kernel_tanh)
        one_pass, general = _ShapeCompiler(primitive_set, codes), _ShapeCompiler(primitive_set, codes)
        general._single_program = lambda tree: None
        rng = np.random.default_rng(3)
        n_whole = 0
        for _ in range(300):
            tree = random_tree(primitive_set, rng)
            fast = one_pass._single_program(tree)
            if fast is None:
                assert any(node.arity and node.name not in codes for node in tree)
                continue
            n_whole += 1
            reference = general._work_out(tree)
            for field in dataclasses.fields(reference):
                expected, got = getattr(reference, field.name), getattr(fast, field.name)
                assert got.dtype == expected.dtype and np.array_equal(got, expected), (field.name, str(tree))
        assert n_whole > 50  # both paths are exercised
