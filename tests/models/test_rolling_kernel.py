"""The rolling IB model's compiled step against its torch step, on the same nets."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from gprl.data import Transitions, collect_transitions
from gprl.models import compiled_kernel, load_model
from gprl.models.rolling import RollingWorldModel

pytestmark = pytest.mark.skipif(not compiled_kernel.available(), reason="numba is not installed")

HISTORY = 30
# One step: each number is a few float32 roundings away from torch's (measured up to 7e-7 of the
# variable's std), so 1e-5 leaves room for other CPUs' vector widths.
ONE_STEP_TOLERANCE = 1e-5
# 100 steps: f and c add up their predicted changes, so the per-step roundings add up too:
# at most 100 x 5e-7 = 5e-5 if none cancelled (measured: 1.5e-6 on this tiny model, 1.5e-5 on the
# paper-trained model of runs/ib-paper); 1e-4 leaves twice that.
ROLLOUT_TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def ib_data():
    return collect_transitions("gprl/IndustrialBenchmark-v0", 3000, seed=0, episode_length=300,
                               setpoints=(30, 60, 90), progress=False)


@pytest.fixture(scope="module")
def backends(ib_data):
    """The compiled and the torch step of one briefly trained model."""
    model = RollingWorldModel(history=HISTORY, max_epochs=1, seed=0, progress=False).fit(ib_data)
    compiled, reference = model.with_kernel_backend("compiled"), model.with_kernel_backend("torch")
    assert (model.kernel_backend_, compiled.kernel_backend_, reference.kernel_backend_) == ("compiled",) * 2 + ("torch",)
    return compiled, reference


def _scales(model: RollingWorldModel) -> torch.Tensor:
    """Each state column's scale: the observation's std in the window, 1 for the hidden states (in [-1, 1])."""
    window = np.tile(model.observation_std_, model.history)
    return torch.as_tensor(np.concatenate([window, np.ones(2 * model.hidden_size)]), dtype=torch.float32)


def _relative_differences(model, first, second, reward_scale) -> tuple[float, float]:
    states = ((first.next_states - second.next_states).abs() / _scales(model)).max().item()
    return states, ((first.rewards - second.rewards).abs() / reward_scale).max().item()


def _random_states(model: RollingWorldModel, n_rows: int, generator: torch.Generator) -> torch.Tensor:
    """Windows around the data's statistics (steerings also beyond [0, 100]) and hidden states in (-1, 1)."""
    mean, std = (torch.as_tensor(values, dtype=torch.float32) for values in (model.observation_mean_,
                                                                              model.observation_std_))
    windows = mean + 2.0 * std * torch.randn(n_rows, model.history, 6, generator=generator)
    hidden = 2.0 * torch.rand(n_rows, 2 * model.hidden_size, generator=generator) - 1.0
    return torch.cat([windows.reshape(n_rows, -1), hidden], dim=1)


@pytest.mark.parametrize("n_rows", [1, 127, 128, 129, 3000])
def test_compiled_step_matches_torch_on_random_states_and_actions(backends, ib_data, n_rows):
    # Row counts on both sides of the 128-row block: the partial last block must be right too.
    compiled, reference = backends
    generator = torch.Generator().manual_seed(n_rows)
    states = _random_states(compiled, n_rows, generator)
    actions = 1.5 * (2.0 * torch.rand(n_rows, 3, generator=generator) - 1.0)  # a third outside [-1, 1]
    result, expected = compiled.step(states, actions), reference.step(states, actions)
    assert result.next_states.dtype == torch.float32 and result.next_states.shape == states.shape
    assert result.next_states.is_contiguous() and result.rewards.shape == (n_rows,)
    width = HISTORY * 6
    assert torch.equal(result.next_states[:, 6:width], states[:, : width - 6])  # the shifted window: a copy
    assert torch.equal(result.next_states[:, :4], expected.next_states[:, :4])  # p carried, v, g, h moved exactly
    assert torch.equal(result.rewards, -result.next_states[:, 5] - 3.0 * result.next_states[:, 4])  # ib_reward's rounding
    states_difference, rewards_difference = _relative_differences(
        compiled, result, expected, float(np.std(ib_data.rewards)))
    assert states_difference < ONE_STEP_TOLERANCE and rewards_difference < ONE_STEP_TOLERANCE
    assert not result.terminals.any() and result.terminals.shape == (n_rows,)


def test_compiled_rollouts_from_real_windows_stay_within_float32_rounding_of_torch(backends, ib_data):
    compiled, reference = backends
    windows = torch.as_tensor(ib_data.history_windows(HISTORY)[::6], dtype=torch.float32)
    ours = theirs = compiled.rollout_states(windows)
    rng, reward_scale = np.random.default_rng(0), float(np.std(ib_data.rewards))
    worst = 0.0
    for _ in range(100):
        actions = torch.as_tensor(rng.uniform(-1.0, 1.0, (len(windows), 3)), dtype=torch.float32)
        result, expected = compiled.step(ours, actions), reference.step(theirs, actions)
        worst = max(worst, *_relative_differences(compiled, result, expected, reward_scale))
        ours, theirs = result.next_states, expected.next_states
    assert worst < ROLLOUT_TOLERANCE


def test_compiled_step_of_a_model_with_its_columns_in_another_order(ib_data):
    # The kernel finds p, v, g, h, f, c and each net's features by name, not by position.
    order = ("c", "h", "p", "f", "v", "g")
    shuffled = Transitions.from_frame(
        ib_data.frame, state_names=order, action_names=ib_data.action_names, action_low=ib_data.action_low,
        action_high=ib_data.action_high, history=ib_data.history)  # no benchmark: it would restore its order
    assert tuple(shuffled.state_names) == order
    model = RollingWorldModel(history=HISTORY, max_epochs=1, seed=0, progress=False).fit(shuffled)
    compiled, reference = model.with_kernel_backend("compiled"), model.with_kernel_backend("torch")
    windows = torch.as_tensor(shuffled.history_windows(HISTORY)[:500], dtype=torch.float32)
    states = compiled.rollout_states(windows)
    actions = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (500, 3)), dtype=torch.float32)
    result, expected = compiled.step(states, actions), reference.step(states, actions)
    steerings = [order.index(name) for name in ("p", "v", "g", "h")]
    assert torch.equal(result.next_states[:, steerings], expected.next_states[:, steerings])
    assert max(_relative_differences(model, result, expected, float(np.std(ib_data.rewards)))) < ONE_STEP_TOLERANCE


def test_compiled_step_gives_the_same_bits_on_one_or_two_threads(backends):
    compiled, _ = backends
    generator = torch.Generator().manual_seed(7)
    states = _random_states(compiled, 20_000, generator)  # 157 blocks: every thread gets many
    actions = 2.0 * torch.rand(20_000, 3, generator=generator) - 1.0
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        single = compiled.step(states, actions)
        torch.set_num_threads(2)
        double = compiled.step(states, actions)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(single.next_states, double.next_states) and torch.equal(single.rewards, double.rewards)


def test_nan_and_inf_propagate_as_in_the_torch_step(backends):
    compiled, reference = backends
    states = _random_states(compiled, 6, torch.Generator().manual_seed(3))
    actions = torch.zeros(6, 3)
    states[0, 4] = float("nan")  # fatigue of the newest observation
    states[1, HISTORY * 6 + 3] = float("nan")  # a unit of the f net's hidden state
    states[2, 0] = float("inf")  # the set point
    states[3, 1] = -float("inf")  # the velocity
    actions[4, 2] = float("nan")
    states[5, 5] = float("nan")  # consumption: the c net does not read it, the f net does
    result, expected = compiled.step(states, actions), reference.step(states, actions)
    assert result.next_states[[0, 1, 4], 4].isnan().all()  # f itself, the f net's state, the action
    assert torch.equal(result.next_states.isnan(), expected.next_states.isnan())
    assert torch.equal(result.next_states.isinf(), expected.next_states.isinf())
    assert torch.equal(result.rewards.isnan(), expected.rewards.isnan())
    finite = result.next_states.isfinite()
    assert torch.allclose(result.next_states[finite], expected.next_states[finite], rtol=1e-5, atol=1e-5)


def test_compiled_step_accepts_zero_rows_and_non_contiguous_states(backends):
    compiled, reference = backends
    assert compiled.step(torch.empty(0, compiled.state_width), torch.empty(0, 3)).next_states.shape == (0, 212)
    wide = _random_states(compiled, 64, torch.Generator().manual_seed(4)).repeat_interleave(2, dim=1)
    strided, actions = wide[:, ::2], torch.zeros(64, 3)  # a view that is not contiguous
    expected = reference.step(strided.contiguous(), actions)
    assert max(_relative_differences(compiled, compiled.step(strided, actions), expected, 1.0)) < ONE_STEP_TOLERANCE


@pytest.mark.parametrize("backend", ["torch", "compiled", "auto"])
def test_save_load_round_trip_keeps_the_kernel_backend(backends, backend, tmp_path):
    model = backends[0].with_kernel_backend(backend)
    loaded = load_model(model.save(tmp_path / backend))
    assert isinstance(loaded, RollingWorldModel)
    assert (loaded.kernel_backend, loaded.kernel_backend_) == (backend, model.kernel_backend_)
    states = _random_states(model, 300, torch.Generator().manual_seed(5))
    actions = torch.zeros(300, 3)
    assert torch.equal(loaded.step(states, actions).next_states, model.step(states, actions).next_states)


def test_unknown_kernel_backend_is_refused(backends, ib_data):
    expected = "kernel_backend must be one of ['auto', 'compiled', 'torch'], got 'gpu'."
    with pytest.raises(ValueError, match=re.escape(expected)):
        RollingWorldModel(kernel_backend="gpu").fit(ib_data)  # before any training
    with pytest.raises(ValueError, match=re.escape(expected)):
        backends[0].with_kernel_backend("gpu")
