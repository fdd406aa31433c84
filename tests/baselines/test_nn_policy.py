"""The NN-policy baseline: its nets, their equivalent equations, and training on the model."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import gprl
from gprl.baselines import available_baselines, get_baseline
from gprl.baselines.networks import InputScaling, NetworkLayout, NeuralPolicy, PolicyBatch
from gprl.baselines.nn_policy import NeuralPolicyBaseline
from gprl.data.start_states import sample_start_states
from gprl.envs.registry import get_benchmark
from gprl.evaluation import rollout_returns
from gprl.gp import default_primitive_set
from gprl.gp.individual import tree_from_prefix_string
from gprl.models.true_dynamics import TrueDynamicsModel
from gprl.policy import Policy
from gprl.search.fitness import ModelReturn

SEARCH = dict(n_start_states=30, horizon=200, seed=3, progress=False)


@pytest.fixture(scope="module")
def mountain_car():
    data = gprl.collect_transitions("gprl/MountainCar-v0", 2000, seed=0)
    return TrueDynamicsModel("gprl/MountainCar-v0"), data


def random_policy(layout: NetworkLayout, seed: int = 0) -> NeuralPolicy:
    rng = np.random.default_rng(seed)
    scaling = InputScaling(rng.normal(size=layout.n_inputs), rng.uniform(0.5, 2.0, layout.n_inputs),
                           rng.normal(size=layout.n_actions), rng.uniform(0.5, 3.0, layout.n_actions))
    names = tuple(f"x{index}" for index in range(layout.n_inputs))
    return NeuralPolicy(layout, rng.normal(size=layout.n_parameters), scaling, names,
                        np.full(layout.n_actions, -1.0), np.full(layout.n_actions, 1.0))


@pytest.mark.parametrize("layout", [NetworkLayout(2, (10, 10), 1), NetworkLayout(5, (4,), 3, n_nets=3),
                                    NetworkLayout(3, (2, 3), 2)])
def test_the_batch_and_the_single_net_compute_the_same_actions(layout):
    policy = random_policy(layout)
    inputs = np.random.default_rng(1).normal(size=(2, 50, layout.n_inputs))
    other = random_policy(layout, seed=9)
    vectors = torch.tensor(np.stack([policy.parameters, other.parameters]), dtype=torch.float64)
    actions = PolicyBatch(layout, vectors, policy.scaling).evaluate(torch.tensor(inputs)).numpy()
    actions = actions.reshape(2, layout.n_actions, 50)
    np.testing.assert_allclose(actions[0].T, policy.raw_outputs(inputs[0]), rtol=1e-12)
    assert not np.allclose(actions[1].T, policy.raw_outputs(inputs[1]))  # the second slab used the second net


@pytest.mark.parametrize("layout", [NetworkLayout(2, (10, 10), 1), NetworkLayout(4, (3,), 3, n_nets=3)])
def test_the_equivalent_equation_computes_the_nets_actions(layout):
    policy = random_policy(layout, seed=4)
    equation = Policy.from_strings(policy.expression_strings(), policy.variables, action_low=-1e9, action_high=1e9)
    inputs = np.random.default_rng(2).normal(size=(40, layout.n_inputs))
    np.testing.assert_allclose(equation.raw_outputs(inputs), policy.raw_outputs(inputs), rtol=1e-9, atol=1e-9)


def test_complexity_counts_the_equivalent_equation_with_the_papers_weights():
    # tanh(w x0 + w x1 + b): 4 + 2 * 3 + 1 + 2 adds = 13; output: 3 * (13 + 2) + 1 + 3 adds = 49
    assert random_policy(NetworkLayout(2, (3,), 1)).complexity() == 49
    # the paper's MC net (2 inputs, 10, 10): 1,681 by this count (the paper prints 1,581)
    assert random_policy(NetworkLayout(2, (10, 10), 1)).complexity() == 1681


def test_a_saved_policy_round_trips_and_a_bad_one_is_refused():
    policy = random_policy(NetworkLayout(3, (4,), 2, n_nets=2))
    data = json.loads(json.dumps(policy.to_dict()))
    again = NeuralPolicy.from_dict(data)
    inputs = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_array_equal(again.raw_outputs(inputs), policy.raw_outputs(inputs))
    data["parameters"] = data["parameters"][:-1]
    with pytest.raises(ValueError, match="parameters must be a list of 42 numbers, got 41"):
        NeuralPolicy.from_dict(data)
    with pytest.raises(ValueError, match="larger than the limit"):
        NeuralPolicy.from_dict({**data, "layout": {"n_inputs": 10**4, "hidden": [10**4], "n_actions": 1}})


def test_batch_fitness_is_the_equations_fitness(mountain_car):
    """A net scored by evaluate_batch gets the return its own equation gets as a GP tree."""
    model, data = mountain_car
    layout = NetworkLayout(2, (1,), 1)
    scaling = InputScaling(np.zeros(2), np.ones(2), np.zeros(1), np.ones(1))
    policy = NeuralPolicy(layout, np.array([0.3, 9.0, 0.01, 2.0, 0.0]), scaling, ("rho", "rho_dot"),
                          np.array([-1.0]), np.array([1.0]))
    (first, first_bias), (second, second_bias) = policy.folded_layers()[0]
    w = lambda value: repr(float(value))
    prefix = (f"add(mul({w(second[0, 0])}, tanh(add(add(mul({w(first[0, 0])}, rho), mul({w(first[1, 0])}, rho_dot)), "
              f"{w(first_bias[0])}))), {w(second_bias[0])})")
    primitive_set = default_primitive_set(("rho", "rho_dot"))
    tree = tree_from_prefix_string(prefix, primitive_set)
    starts = sample_start_states("initial", n=40, rng=0, physics=get_benchmark("mountain-car").make_physics())
    fitness = ModelReturn(model, starts, primitive_set=primitive_set, horizon=200, gamma=0.985, cache=False)
    batch = PolicyBatch(layout, torch.tensor(policy.parameters, dtype=torch.float32).unsqueeze(0), scaling)
    assert fitness.evaluate_batch(batch, 1)[0] == pytest.approx(fitness([[tree]])[0], rel=1e-6)
    assert fitness.evaluate_batch(batch, 1)[0] > -199  # it is a policy that drives, not a constant


def test_cma_es_trains_a_net_that_reaches_the_goal_and_is_reproducible(mountain_car):
    model, data = mountain_car
    global_state = np.random.get_state()[1].copy()
    search = gprl.GPRL(**SEARCH)
    first = NeuralPolicyBaseline(n_generations=6, population_size=10, seed=5, progress=False).fit(model, data, search)
    assert np.array_equal(np.random.get_state()[1], global_state)  # cma's draws left numpy's global state alone
    second = NeuralPolicyBaseline(n_generations=2, population_size=10, seed=5, progress=False).fit(model, data, search)
    columns = ["best", "median", "sigma"]
    assert first.history_[columns].iloc[:2].equals(second.history_[columns])  # same seed, same samples
    assert first.history_["best_so_far"].is_monotonic_increasing
    assert first.history_["best_so_far"].iloc[-1] > first.history_["median"].iloc[0]
    np.testing.assert_array_equal(first.start_states_, second.start_states_)
    physics = get_benchmark("mountain-car").make_physics()
    starts = sample_start_states("initial", n=200, rng=11, physics=physics)
    returns, reached = rollout_returns(physics, first.policy_, starts, 200, physics.gamma)
    assert reached.mean() > 0.9  # the zero action reaches the goal from none of them
    assert returns.mean() > -80


def test_the_baseline_is_registered():
    assert "nn-policy" in available_baselines()
    assert get_baseline("nn-policy") is NeuralPolicyBaseline
    assert NeuralPolicyBaseline().layout_for(180, 3, history=30) == NetworkLayout(180, (20,), 3, n_nets=3)
    assert NeuralPolicyBaseline().layout_for(4, 1, history=0) == NetworkLayout(4, (10, 10), 1)


def test_per_action_fronts_combine_into_the_least_summed_error_per_complexity():
    from gprl.cli.baseline import combine_fronts

    first = [(1.0, 3.0, "a1"), (3.0, 1.0, "a3")]
    second = [(1.0, 2.0, "b1"), (2.0, 0.5, "b2")]
    combined = combine_fronts([first, second])
    # 2: a1+b1 = 5; 3: a1+b2 = 3.5; 4: a3+b1 = 3 ; 5: a3+b2 = 1.5 -- each beats every simpler one
    assert combined == [(2.0, 5.0, ("a1", "b1")), (3.0, 3.5, ("a1", "b2")), (4.0, 3.0, ("a3", "b1")),
                        (5.0, 1.5, ("a3", "b2"))]
    assert combine_fronts([[(1.0, 1.0, "x"), (2.0, 2.0, "y")]]) == [(1.0, 1.0, ("x",))]  # dominated: dropped


def test_imitation_data_are_the_policys_own_live_states_and_actions(mountain_car):
    from gprl.baselines.imitation import imitation_data

    model, data = mountain_car
    physics = get_benchmark("mountain-car").make_physics()
    policy = random_policy(NetworkLayout(2, (3,), 1), seed=1)
    policy = NeuralPolicy(policy.layout, policy.parameters, InputScaling(np.zeros(2), np.ones(2), np.zeros(1),
                                                                         np.ones(1)),
                          ("rho", "rho_dot"), np.array([-1.0]), np.array([1.0]))
    observations, actions = imitation_data(model, policy, n_samples=300, horizon=50, protocol="initial",
                                           physics=physics, transitions=data, round_size=10)
    assert observations.shape == (300, 2) and actions.shape == (300, 1)
    np.testing.assert_allclose(actions, policy(observations), atol=1e-6)
    assert not physics.terminal(observations).any()
    assert len(np.unique(observations, axis=0)) == 300  # drawn without replacement from distinct visited states


def test_a_registered_baseline_must_be_a_class_with_fit():
    from gprl.baselines import _baseline_problem

    assert _baseline_problem(NeuralPolicyBaseline) is None
    assert "expected a class with a fit method, got int 42" in _baseline_problem(42)
    assert "expected a class with a fit method" in _baseline_problem(NeuralPolicyBaseline())  # an instance
