"""RecurrentWorldModel: learning f and c on IB data, exact steerings, rolling windows."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch

from change_quality import NoChangeModel, window_change_scores
from gprl.data import collect_transitions
from gprl.envs import IB_OBSERVATION_NAMES, apply_action_to_observation, ib_reward
from gprl.exceptions import NotFittedError
from gprl.models import RecurrentWorldModel, load_model

HISTORY = 30


@pytest.fixture(scope="module")
def ib_data():
    return collect_transitions(
        "gprl/IndustrialBenchmark-v0", 3000, seed=0, episode_length=300, setpoints=(30, 60, 90)
    )


@pytest.fixture(scope="module")
def ib_model(ib_data):
    """Trained briefly: enough for the tests of the step's mechanics, not for its accuracy."""
    return RecurrentWorldModel(history=HISTORY, hidden_size=16, head_size=16, max_epochs=8, seed=0).fit(ib_data)


@pytest.fixture(scope="module")
def accurate_ib_model():
    """Twice the data and longer training: the change of f and c is mostly noise on little data."""
    data = collect_transitions(
        "gprl/IndustrialBenchmark-v0", 6000, seed=0, episode_length=300, setpoints=(30, 60, 90)
    )
    return RecurrentWorldModel(
        history=HISTORY, hidden_size=16, head_size=16, max_epochs=12, learning_rate=1e-2, seed=0
    ).fit(data)


@pytest.fixture(scope="module")
def ib_held_out():
    """Fresh episodes (another seed): data neither model has seen."""
    return collect_transitions(
        "gprl/IndustrialBenchmark-v0", 1500, seed=1, episode_length=300, setpoints=(30, 60, 90)
    )


# The accurate model scores about 0.73 (f) and 0.64 (c); predicting no change scores >= 1.
MAX_RELATIVE_CHANGE_RMSE = 0.85


def assert_predicts_the_change_of_fatigue_and_consumption(model, transitions):
    scores = window_change_scores(model, transitions, ("f", "c"))
    assert all(score < MAX_RELATIVE_CHANGE_RMSE for score in scores.values()), scores


def _windows(data, rows):
    windows = torch.as_tensor(data.history_windows(HISTORY)[rows], dtype=torch.float32)
    return windows, torch.as_tensor(data.actions[rows], dtype=torch.float32)


@pytest.mark.slow
def test_recurrent_model_learns_the_change_of_fatigue_and_consumption(accurate_ib_model, ib_held_out):
    assert_predicts_the_change_of_fatigue_and_consumption(accurate_ib_model, ib_held_out)


def test_the_change_check_rejects_a_model_that_predicts_no_change(ib_model, ib_held_out):
    with pytest.raises(AssertionError):
        assert_predicts_the_change_of_fatigue_and_consumption(NoChangeModel(ib_model), ib_held_out)


def test_generalisation_errors_report_fatigue_and_consumption(ib_model):
    errors = ib_model.generalisation_errors_.set_index("variable")
    assert list(errors.index) == ["f", "c"]
    assert errors[["rmse", "relative_delta_rmse"]].notna().all().all(), errors


def test_step_shifts_the_window_and_puts_the_new_observation_first(ib_model, ib_data):
    windows, actions = _windows(ib_data, np.arange(100, 164))
    next_windows = ib_model.step(windows, actions).next_states
    assert next_windows.shape == windows.shape
    assert torch.equal(next_windows[:, 1:], windows[:, :-1])


def test_step_advances_steerings_exactly_and_carries_the_setpoint(ib_model, ib_data):
    windows, actions = _windows(ib_data, np.arange(50, 90))
    actions = actions * 1.5  # some outside [-1, 1]: clipped like the real system
    newest = ib_model.step(windows, actions).next_states[:, 0]
    expected = apply_action_to_observation(windows[:, 0], actions)
    columns = [IB_OBSERVATION_NAMES.index(name) for name in ("p", "v", "g", "h")]
    assert torch.equal(newest[:, columns], expected[:, columns])
    real_next = torch.as_tensor(ib_data.next_states[50:90], dtype=torch.float32)
    torch.testing.assert_close(newest[:, columns[:1]], real_next[:, columns[:1]])


def test_reward_is_minus_consumption_minus_three_fatigue_and_never_terminal(ib_model, ib_data):
    windows, actions = _windows(ib_data, np.arange(10))
    result = ib_model.step(windows, actions)
    torch.testing.assert_close(result.rewards, ib_reward(result.next_states[:, 0]))
    assert not result.terminals.any() and result.terminals.dtype == torch.bool


@pytest.mark.parametrize("n_rows", [1, 7], ids=["one", "seven"])
def test_step_works_for_small_batches(ib_model, ib_data, n_rows):
    windows, actions = _windows(ib_data, np.arange(n_rows))
    batch = ib_model.step(windows, actions).next_states
    single = ib_model.step(windows[-1:], actions[-1:]).next_states
    torch.testing.assert_close(batch[-1:], single, rtol=1e-5, atol=1e-4)


def test_step_rejects_windows_of_the_wrong_length(ib_model):
    with pytest.raises(ValueError, match=re.escape("observation windows of shape (batch, 30, 6)")):
        ib_model.step(torch.zeros(2, 29, 6), torch.zeros(2, 3))


def test_save_load_round_trip_gives_identical_steps(ib_model, ib_data, tmp_path):
    ib_model.save(tmp_path)
    tensors = torch.load(tmp_path / "weights.pt", weights_only=True)
    assert all(isinstance(value, torch.Tensor) for value in tensors.values())
    assert json.loads((tmp_path / "model.json").read_text())["class"] == "recurrent"
    loaded = load_model(tmp_path)
    windows, actions = _windows(ib_data, np.arange(200, 240))
    for original, restored in zip(ib_model.step(windows, actions), loaded.step(windows, actions)):
        assert torch.equal(original, restored)


@pytest.mark.parametrize("name, value, message", [
    ("hidden_size", 10**9, "gru.weight_hh_l0 has shape (48, 16), expected (3000000000, 1000000000)"),
    ("head_size", 10**9, "head.2.weight has shape (1, 16), expected (1, 1000000000)"),
    ("history", 10**9, "history is 1,000,000,000, more than the limit of 1,000 lags"),
])
def test_a_model_json_asking_for_huge_nets_or_windows_is_refused_before_building_them(ib_model, tmp_path, name,
                                                                                       value, message):
    ib_model.save(tmp_path)
    metadata = json.loads((tmp_path / "model.json").read_text())
    metadata["parameters"][name] = value
    (tmp_path / "model.json").write_text(json.dumps(metadata))
    with pytest.raises(ValueError, match=re.escape(message)) as error:
        load_model(tmp_path)
    assert str(error.value).startswith(str(tmp_path))


def test_recurrent_model_rejects_data_without_ib_observations(tiny_transitions):
    with pytest.raises(ValueError, match=re.escape("use MLPWorldModel for other data")):
        RecurrentWorldModel(history=2).fit(tiny_transitions, validation=tiny_transitions)


def test_unfitted_recurrent_model_raises_not_fitted_error():
    with pytest.raises(NotFittedError, match=re.escape("before step()")):
        RecurrentWorldModel().step(torch.zeros(1, 30, 6), torch.zeros(1, 3))
