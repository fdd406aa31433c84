"""MLPWorldModel: the fused kernel, learning, persistence, batching and absorbing states."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch

from change_quality import NoChangeModel, markov_change_scores
from gprl.cli.timers import model_step_rows_per_second
from gprl.data import collect_transitions
from gprl.envs import make_physics
from gprl.exceptions import NotFittedError
from gprl.models.fused import FusedMLPKernel, StackedMLPs
from gprl.models.mlp import MLPWorldModel, absorbed_rows
from gprl.models.serialization import METADATA_FILE, WEIGHTS_FILE


@pytest.fixture(scope="module")
def mountain_car_data():
    return collect_transitions("gprl/MountainCar-v0", 3000, seed=0)


@pytest.fixture(scope="module")
def mountain_car_model(mountain_car_data):
    return MLPWorldModel(max_epochs=30, seed=0).fit(mountain_car_data)


@pytest.fixture(scope="module")
def mountain_car_held_out():
    """Fresh episodes (another seed): data the model has never seen."""
    return collect_transitions("gprl/MountainCar-v0", 1000, seed=1)


# The fixture's model scores 0.04 (rho) and 0.12 (rho_dot); predicting no change scores >= 1.
MAX_RELATIVE_CHANGE_RMSE = 0.3


def assert_predicts_the_change(model, transitions):
    scores = markov_change_scores(model, transitions)
    assert all(score < MAX_RELATIVE_CHANGE_RMSE for score in scores.values()), scores


def _random_rows(model, n_rows, seed=0):
    rng = np.random.default_rng(seed)
    n_states = len(model.state_names)
    states = rng.normal(model.input_mean_[:n_states], model.input_std_[:n_states], size=(n_rows, n_states))
    actions = rng.uniform(-1.0, 1.0, size=(n_rows, len(model.action_names)))
    return torch.as_tensor(states, dtype=torch.float32), torch.as_tensor(actions, dtype=torch.float32)


def test_fused_kernel_equals_separate_per_variable_modules():
    generator = torch.Generator().manual_seed(0)
    stack = StackedMLPs(5, 4, (10, 10, 10), generator=generator)
    rng = np.random.default_rng(1)
    input_shift, input_scale = rng.normal(size=5), rng.uniform(0.5, 2.0, size=5)
    output_shift, output_scale = rng.normal(size=4), rng.uniform(0.01, 1.0, size=4)
    kernel = FusedMLPKernel(
        list(stack.weights), list(stack.biases), input_shift=input_shift, input_scale=input_scale,
        output_shift=output_shift, output_scale=output_scale, chunk_size=1000,
    )
    inputs = torch.randn(2500, 5, generator=generator, dtype=torch.float64)
    fused = kernel([inputs[:, :4], inputs[:, 4:]]).double()

    normalised = ((inputs - torch.as_tensor(input_shift)) / torch.as_tensor(input_scale)).float()
    with torch.no_grad():
        separate = torch.cat([module(normalised) for module in stack.to_modules()], dim=1).double()
    expected = torch.as_tensor(output_shift) + torch.as_tensor(output_scale) * separate
    torch.testing.assert_close(fused, expected, rtol=1e-5, atol=1e-5)


def test_fused_kernel_without_hidden_layers_is_affine():
    stack = StackedMLPs(3, 2, (), generator=torch.Generator().manual_seed(0))
    kernel = FusedMLPKernel(
        list(stack.weights), list(stack.biases), input_shift=np.zeros(3), input_scale=np.ones(3),
        output_shift=np.zeros(2), output_scale=np.ones(2),
    )
    inputs = torch.randn(10, 3)
    with torch.no_grad():
        torch.testing.assert_close(kernel([inputs]), stack(inputs))


def test_model_step_equals_per_variable_modules(mountain_car_model):
    model = mountain_car_model
    states, actions = _random_rows(model, 500)
    inputs = torch.cat([states, actions], dim=1).double()
    normalised = ((inputs - torch.as_tensor(model.input_mean_)) / torch.as_tensor(model.input_std_)).float()
    with torch.no_grad():
        outputs = torch.cat([module(normalised) for module in model.per_variable_modules()], dim=1).double()
    expected = states.double() + torch.as_tensor(model.delta_mean_) + torch.as_tensor(model.delta_std_) * outputs
    torch.testing.assert_close(model.step(states, actions).next_states.double(), expected, rtol=1e-5, atol=1e-5)


def test_mlp_learns_the_change_of_the_mountain_car_state(mountain_car_model, mountain_car_held_out):
    assert_predicts_the_change(mountain_car_model, mountain_car_held_out)


def test_the_change_check_rejects_a_model_that_predicts_no_change(mountain_car_model, mountain_car_held_out):
    with pytest.raises(AssertionError):
        assert_predicts_the_change(NoChangeModel(mountain_car_model), mountain_car_held_out)


def test_generalisation_errors_report_the_change_error_on_held_out_episodes(mountain_car_model, mountain_car_data):
    errors = mountain_car_model.generalisation_errors_.set_index("variable")
    _, _, generalisation = mountain_car_data.split((0.8, 0.1, 0.1), seed=0)
    expected = markov_change_scores(mountain_car_model, generalisation)
    assert errors["relative_delta_rmse"].to_dict() == pytest.approx(expected, rel=1e-6)


def test_known_reward_and_terminal_come_from_the_physics(mountain_car_model):
    states, actions = _random_rows(mountain_car_model, 300)
    result = mountain_car_model.step(states, actions)
    physics = make_physics("gprl/MountainCar-v0")
    torch.testing.assert_close(result.rewards, physics.reward(result.next_states).float())
    assert torch.equal(result.terminals, physics.terminal(result.next_states))
    assert result.next_states.dtype == torch.float32 and result.terminals.dtype == torch.bool


def test_save_load_round_trip_gives_identical_steps(mountain_car_model, tmp_path):
    mountain_car_model.save(tmp_path)
    loaded = MLPWorldModel.load(tmp_path)
    states, actions = _random_rows(mountain_car_model, 1000)
    for original, restored in zip(mountain_car_model.step(states, actions), loaded.step(states, actions)):
        assert torch.equal(original, restored)
    assert loaded.generalisation_errors_.equals(mountain_car_model.generalisation_errors_)


def test_saved_files_hold_only_tensors_and_json(mountain_car_model, tmp_path):
    mountain_car_model.save(tmp_path)
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted([WEIGHTS_FILE, METADATA_FILE])
    tensors = torch.load(tmp_path / WEIGHTS_FILE, weights_only=True)
    assert tensors and all(isinstance(value, torch.Tensor) for value in tensors.values())
    metadata = json.loads((tmp_path / METADATA_FILE).read_text())
    assert metadata["class"] == "mlp"
    assert metadata["state_names"] == ["rho", "rho_dot"]


@pytest.mark.parametrize("n_rows", [1, 7, 40_000], ids=["one", "seven", "three-chunks"])
def test_step_works_for_any_batch_size(mountain_car_model, n_rows):
    states, actions = _random_rows(mountain_car_model, n_rows)
    result = mountain_car_model.step(states, actions)
    assert result.next_states.shape == (n_rows, 2)
    assert result.rewards.shape == (n_rows,) and result.terminals.shape == (n_rows,)
    small = mountain_car_model.step(states[-3:], actions[-3:])
    torch.testing.assert_close(result.next_states[-3:], small.next_states, rtol=1e-6, atol=1e-6)


def test_step_accepts_float64_inputs_and_returns_float32(mountain_car_model):
    states, actions = _random_rows(mountain_car_model, 20)
    double = mountain_car_model.step(states.double(), actions.double())
    torch.testing.assert_close(double.next_states, mountain_car_model.step(states, actions).next_states)
    assert double.next_states.dtype == torch.float32


def test_step_clips_actions_to_the_bounds(mountain_car_model):
    states, _ = _random_rows(mountain_car_model, 10)
    pushed = mountain_car_model.step(states, torch.full((10, 1), 7.0)).next_states
    assert torch.equal(pushed, mountain_car_model.step(states, torch.ones(10, 1)).next_states)


def test_step_rejects_states_of_the_wrong_width(mountain_car_model):
    with pytest.raises(ValueError, match=re.escape("states must have shape (batch, 2)")):
        mountain_car_model.step(torch.zeros(4, 3), torch.zeros(4, 1))


def test_unfitted_model_raises_not_fitted_error():
    with pytest.raises(NotFittedError, match=re.escape("call fit(transitions) before step()")):
        MLPWorldModel().step(torch.zeros(1, 2), torch.zeros(1, 1))


def test_absorbed_rows_are_the_rows_whose_state_is_already_terminal():
    data = collect_transitions("gprl/CartPole-v0", 2000, seed=0)
    physics = make_physics("gprl/CartPole-v0")
    assert np.array_equal(absorbed_rows(data), physics.terminal(data.states))
    assert absorbed_rows(data).any()


def test_learned_reward_model_predicts_reward_and_terminal():
    data = collect_transitions("gprl/CartPole-v0", 2000, seed=0)
    model = MLPWorldModel(reward="learned", max_epochs=40, seed=0).fit(data)
    terminals = model.step(data.states, data.actions).terminals.numpy()
    # 88% of these rows are terminal, so "always terminal" has accuracy 0.88; balanced
    # accuracy (the mean of the two classes' recalls) scores any constant flag 0.5.
    balanced_accuracy = (terminals[data.terminals].mean() + (~terminals[~data.terminals]).mean()) / 2
    assert balanced_accuracy > 0.75
    # The cart-pole reward is a step function (0, -0.1, -1): far better than a constant, not exact.
    assert model.generalisation_errors_.set_index("variable").loc["reward", "relative_rmse"] < 0.8


def test_fit_accepts_an_explicit_validation_set(mountain_car_data):
    train, validation = mountain_car_data.split((0.8, 0.2), seed=1)
    model = MLPWorldModel(max_epochs=2).fit(train, validation=validation)
    assert len(model.generalisation_errors_) == 2
    assert set(model.training_history_["group"]) == {"dynamics:rho", "dynamics:rho_dot"}


def test_known_reward_needs_a_benchmark(tiny_transitions):
    expected = ("reward='learned' (gprl fit --reward learned), or name the benchmark the data come from "
                "(Transitions.load(..., benchmark=...), gprl fit --benchmark NAME)")
    with pytest.raises(ValueError, match=re.escape(expected)):
        MLPWorldModel().fit(tiny_transitions, validation=tiny_transitions)


def test_both_kernel_backends_step_the_same_model_alike(mountain_car_model):
    states, actions = _random_rows(mountain_car_model, 3000, seed=7)
    compiled = mountain_car_model.with_kernel_backend("compiled")
    reference = mountain_car_model.with_kernel_backend("torch")
    assert (compiled.kernel_backend_, reference.kernel_backend_) == ("compiled", "torch")
    first, second = compiled.step(states, actions), reference.step(states, actions)
    torch.testing.assert_close(first.next_states, second.next_states, rtol=1e-5, atol=1e-6)
    # The task layer sees next states equal to float32 rounding: rewards and flags agree
    # except where a rounding error sits on the goal line (none in these rows).
    assert torch.equal(first.terminals, second.terminals) and torch.equal(first.rewards, second.rewards)


def test_unknown_kernel_backend_is_rejected(mountain_car_data):
    with pytest.raises(ValueError, match=re.escape("kernel_backend must be one of ['auto', 'compiled', 'torch']")):
        MLPWorldModel(kernel_backend="gpu").fit(mountain_car_data)


def test_unknown_reward_option_is_rejected(mountain_car_data):
    with pytest.raises(ValueError, match=re.escape("reward must be one of ['known', 'learned'], got 'guess'")):
        MLPWorldModel(reward="guess").fit(mountain_car_data)


def test_step_benchmark_reports_rows_per_second_and_flops(mountain_car_model):
    result = model_step_rows_per_second(mountain_car_model, n_rows=20_000, repeats=2, peak_gflops=100.0)
    assert result["rows_per_second"] > 0
    assert result["flops_per_row"] == 2 * 2 * (3 * 10 + 10 * 10 + 10 * 10 + 10)
    assert result["fraction_of_matmul_peak"] == pytest.approx(result["achieved_gflops"] / 100.0)


def test_same_seed_gives_identical_models(mountain_car_data):
    first = MLPWorldModel(max_epochs=3, seed=7).fit(mountain_car_data)
    second = MLPWorldModel(max_epochs=3, seed=7).fit(mountain_car_data)
    for weight, other in zip(first.dynamics_.weights, second.dynamics_.weights):
        assert torch.equal(weight, other)
