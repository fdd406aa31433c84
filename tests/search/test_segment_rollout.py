"""Rollouts over per-policy segments of live rows give the dense block's fitness bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gprl.envs.cart_pole import CartPolePhysics
from gprl.gp.primitive_set import default_primitive_set
from gprl.search import programs, step_kernels
from gprl.search.fitness import ModelReturn
from gprl.search.interpreter import compile_population
from tests.search.test_fitness import PartlyInfiniteModel, PhysicsModel, WindowModel, cart_pole_starts, tree_of
from tests.search.test_interpreter import VARIABLES, random_inputs, random_tree
from tests.search.test_programs import _primitive_set_with_user_nodes, _same

pytestmark = pytest.mark.skipif(not (programs.available() and step_kernels.available()),
                                reason="segments need the numba kernels")


def test_segments_give_each_group_the_outputs_of_its_own_rows():
    primitive_set = _primitive_set_with_user_nodes()  # tanh and user nodes: externals at several levels
    rng = np.random.default_rng(3)
    n_groups, n_outputs = 40, 2
    trees = [random_tree(primitive_set, rng, max_depth=6) for _ in range(n_groups * n_outputs)]
    compiled = compile_population(trees, primitive_set, input_index=np.repeat(np.arange(n_groups), n_outputs))
    assert compiled.tables.n_externals > 0
    counts = rng.integers(0, 30, n_groups)
    counts[5] = 0
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rows = torch.from_numpy(random_inputs(rng, int(counts.sum()), dtype=np.float32))
    outputs = torch.from_numpy(compiled.evaluate_segments(rows, starts, counts))
    for group in range(n_groups):
        segment = rows[starts[group]: starts[group] + counts[group]]
        expected = compiled.evaluate(torch.zeros(n_groups, len(segment), len(VARIABLES)).index_copy_(
            0, torch.tensor([group]), segment.unsqueeze(0)))
        expected = expected.view(n_groups, n_outputs, -1)[group].T
        assert _same(outputs[starts[group]: starts[group] + counts[group]], expected)
    kept = np.array([3, 7, 8, 39])  # a subset keeps reading its own segments
    subset = compiled.subset(kept)
    kept_rows = torch.cat([rows[starts[g]: starts[g] + counts[g]] for g in kept])
    kept_starts = np.concatenate([[0], np.cumsum(counts[kept])[:-1]])
    assert _same(torch.from_numpy(subset.evaluate_segments(kept_rows, kept_starts, counts[kept])),
                 torch.cat([outputs[starts[g]: starts[g] + counts[g]] for g in kept]))


def _population(primitive_set, rng, n_random: int) -> list:
    """Random grown policies, balancing controllers and ones that blow up."""
    population = [[random_tree(primitive_set, rng, max_depth=5)] for _ in range(n_random)]
    population += [[tree_of(f"mul({gain}, add(tanh(theta), mul({rate}, theta_dot)))", primitive_set)]
                   for gain, rate in zip(rng.uniform(-5, 15, 30), rng.uniform(0, 1, 30))]
    return population + [[tree_of("mul(mul(1e30, 1e30), theta_dot)", primitive_set)]]


def _both_paths(model, starts, population, arguments, must_beat):
    results = []
    for segments in (True, False):
        fitness = ModelReturn(model, starts, **arguments)
        fitness._rollouts.segments = segments
        results.append((fitness(population, must_beat=must_beat), fitness))
    return results


@pytest.mark.parametrize("model_class", [PhysicsModel, PartlyInfiniteModel])
def test_segment_rollouts_match_the_dense_block_bit_for_bit(model_class):
    physics = CartPolePhysics()
    primitive_set = default_primitive_set(physics.state_names)
    rng = np.random.default_rng(11)
    population = _population(primitive_set, rng, 80)
    starts = cart_pole_starts(physics, 60)
    starts[:, 2] = np.minimum(starts[:, 2], 1.0)  # only policies that push the cart right break the model
    arguments = dict(primitive_set=primitive_set, horizon=100, gamma=0.97, cache=False, dtype=torch.float32)
    must_beat = np.where(np.arange(len(population)) % 3 == 0, -20.0, -np.inf)  # some are pruned
    (segmented, first), (dense, second) = _both_paths(model_class(physics), starts, population, arguments, must_beat)
    np.testing.assert_array_equal(segmented, dense)
    assert first.stats.n_rows_stepped == second.stats.n_rows_stepped
    assert (first.n_nonfinite, first.stats.n_pruned) == (second.n_nonfinite, second.stats.n_pruned)
    assert first.stats.n_pruned > 0 and 1 <= first.n_nonfinite < len(population) - 10


@pytest.mark.parametrize("fresh", [False, True])
def test_segment_rollouts_match_on_a_history_model_with_two_actions(fresh):
    model = WindowModel()
    model.step_returns_new_states = fresh  # torch.cat: it does; then no copy is made
    names = ("x_0", "y_0", "x_1", "y_1", "x_2", "y_2")
    primitive_set = default_primitive_set(names)
    rng = np.random.default_rng(5)
    population = [[random_tree(primitive_set, rng, max_depth=4) for _ in range(2)] for _ in range(50)]
    starts = rng.normal(size=(25, 3, 2))
    arguments = dict(primitive_set=primitive_set, horizon=30, gamma=0.9, cache=False, dtype=torch.float32,
                     normalization=([0.1, -0.2], [1.5, 0.5]))
    (segmented, _), (dense, _) = _both_paths(model, starts, population, arguments, None)
    np.testing.assert_array_equal(segmented, dense)
