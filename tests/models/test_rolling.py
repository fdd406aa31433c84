"""RollingWorldModel: the recurrent IB model that warms up once and then carries its hidden state."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

import gprl
from gprl.data import collect_transitions, sample_start_states
from gprl.envs import IB_OBSERVATION_NAMES, apply_action_to_observation
from gprl.models import RecurrentWorldModel, load_model
from gprl.models.rolling import RollingWorldModel
from gprl.search.fitness import ModelReturn

HISTORY = 30


@pytest.fixture(scope="module")
def ib_data():
    return collect_transitions("gprl/IndustrialBenchmark-v0", 3000, seed=0, episode_length=300, setpoints=(30, 60, 90))


@pytest.fixture(scope="module")
def models(ib_data):
    """A rolling model and the windowed model with the very same nets (trained briefly)."""
    rolling = RollingWorldModel(history=HISTORY, max_epochs=3, seed=0, progress=False).fit(ib_data)
    windowed = RecurrentWorldModel.__new__(RecurrentWorldModel)
    windowed.__dict__.update(rolling.__dict__)
    return rolling, windowed


def test_the_first_step_from_a_window_is_the_windowed_models(models, ib_data):
    rolling, windowed = models
    rolling = rolling.with_kernel_backend("torch")  # the same torch operations: the same bits
    windows = torch.as_tensor(ib_data.history_windows(HISTORY)[:200], dtype=torch.float32)
    actions = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (200, 3)), dtype=torch.float32)
    expected = windowed.step(windows, actions)
    states = rolling.rollout_states(windows)
    assert states.shape == (200, HISTORY * 6 + 2 * rolling.hidden_size) == (200, rolling.state_width)
    assert torch.equal(states[:, : HISTORY * 6], windows.reshape(200, -1))  # the window comes first, lag-major
    result = rolling.step(states, actions)
    assert torch.equal(result.next_states[:, : HISTORY * 6], expected.next_states.reshape(200, -1))
    assert torch.equal(result.rewards, expected.rewards)


def test_later_steps_shift_the_window_move_the_steerings_exactly_and_update_the_hidden_state(models, ib_data):
    rolling, _ = models
    states = rolling.rollout_states(torch.as_tensor(ib_data.history_windows(HISTORY)[:50], dtype=torch.float32))
    actions = torch.full((50, 3), 0.7)
    for _ in range(5):
        result = rolling.step(states, actions)
        newest, previous = result.next_states[:, :6], states[:, :6]
        assert torch.equal(result.next_states[:, 6 : HISTORY * 6], states[:, : (HISTORY - 1) * 6])
        exact = apply_action_to_observation(previous.double(), actions.double())
        steerings = [IB_OBSERVATION_NAMES.index(name) for name in ("p", "v", "g", "h")]
        np.testing.assert_allclose(newest[:, steerings].numpy(), exact[:, steerings].numpy(), rtol=1e-5, atol=1e-4)
        assert not torch.equal(result.next_states[:, HISTORY * 6 :], states[:, HISTORY * 6 :])
        states = result.next_states


def test_a_search_rolls_the_hidden_state_through_its_rollouts(models, ib_data):
    rolling, _ = models
    search = gprl.GPRL(population_size=8, n_generations=1, n_start_states=6, horizon=10, start_states="data",
                       n_mutation_copies=2, seed=0).fit(rolling, ib_data)
    assert len(search.pareto_front_) >= 1 and np.isfinite(search.history_["best_fitness"]).all()
    # The model return of a policy is the mean reward per step of rolling the states forward by hand.
    starts = sample_start_states("data", transitions=ib_data, n=6, rng=np.random.default_rng(3), history=HISTORY)
    fitness = ModelReturn(rolling, starts, primitive_set=search.primitive_set_, horizon=10, gamma=1.0,
                                      per_step=True, normalization=None)
    policy = search.population_[0]
    states = rolling.rollout_states(torch.as_tensor(starts, dtype=torch.float32))
    total = torch.zeros(6, dtype=torch.float64)
    for _ in range(10):
        actions = gprl.Policy.from_tree(policy, search.primitive_set_, action_low=-1.0, action_high=1.0,
                                        history=HISTORY)(states[:, : HISTORY * 6].double().numpy())
        result = rolling.step(states, torch.as_tensor(actions, dtype=torch.float32))
        total += result.rewards.double()
        states = result.next_states
    assert fitness([policy])[0] == pytest.approx(float((total / 10).mean()), rel=1e-4)


def test_save_load_round_trip_gives_identical_steps(models, ib_data, tmp_path):
    rolling, _ = models
    loaded = load_model(rolling.save(tmp_path / "rolling"))
    assert isinstance(loaded, RollingWorldModel)
    windows = torch.as_tensor(ib_data.history_windows(HISTORY)[:20], dtype=torch.float32)
    actions = torch.zeros(20, 3)
    assert torch.equal(loaded.step(loaded.rollout_states(windows), actions).next_states,
                       rolling.step(rolling.rollout_states(windows), actions).next_states)


def test_windows_instead_of_rolling_states_are_refused_with_what_to_do(models):
    rolling, _ = models
    with pytest.raises(ValueError, match=re.escape("build them with rollout_states(windows)")):
        rolling.step(torch.zeros(4, HISTORY, 6), torch.zeros(4, 3))
    with pytest.raises(ValueError, match=re.escape(f"windows must have shape (batch, {HISTORY}, 6)")):
        rolling.rollout_states(torch.zeros(4, 6))


def test_free_run_sequences_stay_within_episodes_and_pair_actions_with_their_outcomes(ib_data):
    from gprl.models.free_run import free_run_sequences

    predicted = [IB_OBSERVATION_NAMES.index("f"), IB_OBSERVATION_NAMES.index("c")]
    windows, actions, targets = free_run_sequences(ib_data, history=4, steps=3, stride=7, predicted=predicted)
    assert windows.shape[1:] == (4, 6) and actions.shape[1:] == (3, 3) and targets.shape[1:] == (3, 2)
    states, episodes = ib_data.states, ib_data.episodes
    row = int(np.flatnonzero((states == windows[5, 0]).all(1))[0])  # the newest observation's row
    np.testing.assert_array_equal(windows[5, 3], states[row - 3])  # oldest last
    np.testing.assert_array_equal(actions[5, 2], ib_data.actions[row + 2])
    np.testing.assert_array_equal(targets[5, 2], ib_data.next_states[row + 2][predicted])
    assert len(set(episodes[row - 3 : row + 3])) == 1
    per_episode = len(range(4 - 1, 300 - 3 + 1, 7))  # the newest rows of windows, every 7th, in each episode
    assert len(windows) == ib_data.n_episodes * per_episode
    with pytest.raises(ValueError, match="episodes of at least history \\+ steps = 400 transitions"):
        free_run_sequences(ib_data, history=30, steps=370, stride=1, predicted=predicted)


def test_free_run_training_lowers_the_free_running_error(ib_data):
    model = RollingWorldModel(history=8, free_run_steps=10, sequence_stride=3, max_epochs=6, seed=0,
                              progress=False).fit(ib_data)
    history = model.training_history_
    first, best = history[history["epoch"] == history["epoch"].min()], history.groupby("group")["validation_loss"].min()
    assert (best.to_numpy() < first.set_index("group").loc[best.index, "validation_loss"].to_numpy()).all()
    assert model.get_params()["training"] == "free_run"
    with pytest.raises(ValueError, match="training must be one of 'free_run', 'one_step'"):
        RollingWorldModel(training="both").fit(ib_data)


@pytest.mark.parametrize("backend", ["torch", "auto"])
def test_stepping_short_rows_gives_the_full_rows_newest_observation_and_hidden_states(models, ib_data, backend):
    rolling = models[0].with_kernel_backend(backend)
    states = rolling.rollout_states(torch.as_tensor(ib_data.history_windows(HISTORY)[:64], dtype=torch.float32))
    window = HISTORY * 6
    short = torch.cat([states[:, :6], states[:, window:]], dim=1)
    assert short.shape[1] == rolling.newest_width and rolling.shifts_window
    rng = np.random.default_rng(1)
    for _ in range(4):
        actions = torch.as_tensor(rng.uniform(-1.5, 1.5, (64, 3)), dtype=torch.float32)
        full, newest = rolling.step(states, actions), rolling.step_newest(short, actions)
        assert torch.equal(newest.next_states, torch.cat([full.next_states[:, :6], full.next_states[:, window:]], 1))
        assert torch.equal(newest.rewards, full.rewards)
        buffer = torch.full_like(short, float("nan"))
        assert rolling.step_newest(short, actions, out=buffer).next_states.data_ptr() == buffer.data_ptr()
        assert torch.equal(buffer, newest.next_states)  # written in place, the same numbers
        states, short = full.next_states, newest.next_states
    with pytest.raises(ValueError, match=rf"shape \(batch, {rolling.newest_width}\) \(newest observation"):
        rolling.step_newest(states, actions)


def test_a_rollout_that_keeps_the_window_itself_scores_as_the_full_rows_bit_for_bit(models, ib_data):
    """Random lagged policies, some blowing up (their rows leave: the ring compacts), over more
    steps than the window holds (the ring wraps), normalised inputs, two chunks of rows."""
    from gprl.gp.primitive_set import default_primitive_set
    from gprl.search.inputs import policy_variables
    from tests.search.test_fitness import tree_of
    from tests.search.test_interpreter import random_tree

    rolling = models[0]
    primitive_set = default_primitive_set(policy_variables(rolling.state_names, HISTORY))
    rng = np.random.default_rng(7)
    population = [[random_tree(primitive_set, rng, max_depth=4) for _ in range(3)] for _ in range(40)]
    lagged = [f"{name}_{lag}" for name, lag in zip(("f", "v", "c", "p"), (0, 29, 12, 3))]
    population += [[tree_of(f"mul(0.01, {name})", primitive_set) for _ in range(3)]
                   for name in lagged]
    population += [[tree_of("mul(mul(1e30, 1e30), f_5)", primitive_set)] * 3]
    # copies whose constants do not change the clipped actions: twin rows, stepped once
    population += [[tree_of(f"mul({gain}, sub(v_{lag}, 50.0))", primitive_set) for lag in (0, 3, 7)]
                   for gain in (100.0, 200.0, 300.0)]
    starts = sample_start_states("data", transitions=ib_data, n=9, rng=np.random.default_rng(2), history=HISTORY)
    results, steps, twins = [], [], []
    for segments, twin_rows in ((True, True), (False, False), (True, False)):
        fitness = ModelReturn(rolling, starts, primitive_set=primitive_set, horizon=45, gamma=0.97, cache=False,
                              dtype=torch.float32, normalization=(ib_data.states.mean(0), ib_data.states.std(0)),
                              chunk_rows=200)
        fitness._rollouts.segments = segments
        fitness._rollouts.twins = twin_rows
        calls = []
        original = rolling.step_newest
        rolling.step_newest = lambda *arguments, **options: calls.append(1) or original(*arguments, **options)
        try:
            results.append(fitness(population))
        finally:
            del rolling.step_newest
        steps.append(len(calls))
        twins.append(fitness.stats.n_twin_rows)
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(results[2], results[1])
    assert steps[0] > 45 and steps[1] == 0  # the ring path stepped short rows, in chunks; the block did not
    assert twins[0] > 45 * 9 and twins[1] == twins[2] == 0  # the saturated copies were stepped once
    torch_step = rolling.with_kernel_backend("torch")  # batched products: no promise per row, no twins
    assert rolling.rows_independent and not torch_step.rows_independent
    fitness = ModelReturn(torch_step, starts, primitive_set=primitive_set, horizon=5, gamma=0.97, cache=False,
                          dtype=torch.float32, normalization=(ib_data.states.mean(0), ib_data.states.std(0)))
    fitness(population)
    assert fitness.stats.n_twin_rows == 0
    assert 1 <= fitness.n_nonfinite < 10
