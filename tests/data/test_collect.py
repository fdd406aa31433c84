"""Tests of gprl.data.collect and gprl.data.protocols: the paper's data protocols."""

from __future__ import annotations

import re

import numpy as np
import pytest

from gprl.data import Transitions, collect_transitions
from gprl.envs.cart_pole import CartPoleEnv, CartPolePhysics
from gprl.envs.mountain_car import MountainCarPhysics
from gprl.envs.registry import get_benchmark

SMALL = {"n_transitions": 300, "episode_length": 100}


def chained(transitions: Transitions) -> bool:
    """Whether every row's next state is the following row's state within each episode."""
    same_episode = transitions.episodes[1:] == transitions.episodes[:-1]
    return bool(
        np.array_equal(
            transitions.next_states[:-1][same_episode], transitions.states[1:][same_episode]
        )
    )


# ---------------------------------------------------------------- MC and CPB protocols
def test_mountain_car_data_follows_the_paper_protocol(mountain_car_data: Transitions) -> None:
    data = mountain_car_data
    first_rows = data.frame[data.frame["step"] == 0]
    assert len(data) == 10_000 and data.n_episodes == 100
    assert data.state_names == ("rho", "rho_dot") and data.action_names == ("force",)
    assert data.benchmark == "gprl/MountainCar-v0" and data.history == 0
    assert (
        first_rows["state_rho"].between(-1.2, 0.6).all()
        and (first_rows["state_rho_dot"] == 0).all()
    )
    assert np.abs(data.actions).max() <= 1.0 and chained(data)


def test_cart_pole_data_has_100_episodes_of_100_steps(cart_pole_data: Transitions) -> None:
    data = cart_pole_data
    assert len(data) == 10_000 and data.n_episodes == 100
    assert (data.frame.groupby("episode")["step"].agg(list) == [list(range(100))] * 100).all()
    assert data.state_names == ("theta", "theta_dot", "rho", "rho_dot") and chained(data)
    assert list(data.frame.dtypes.astype(str)) == ["int64", "int64"] + ["float64"] * 10 + ["bool"]


def test_most_cart_pole_data_states_have_failed(cart_pole_data: Transitions) -> None:
    failed_share = CartPolePhysics().terminal(cart_pole_data.states).mean()
    assert 0.75 < failed_share < 0.92  # docs/benchmarks.md §5: about 84-86 %


@pytest.mark.parametrize("physics", [MountainCarPhysics(), CartPolePhysics()], ids=["mc", "cpb"])
def test_same_seed_gives_identical_data_and_another_seed_differs(physics: object) -> None:
    first = collect_transitions(physics, seed=7, **SMALL)
    assert first == collect_transitions(physics, seed=7, **SMALL)
    assert first != collect_transitions(physics, seed=8, **SMALL)


def test_random_walk_actions_move_in_small_bounded_steps() -> None:
    data = collect_transitions(CartPolePhysics(), seed=0, action_process="random_walk", **SMALL)
    actions = data.actions[:, 0].reshape(3, 100)
    assert np.abs(np.diff(actions, axis=1)).max() < 0.6 and np.abs(actions).max() <= 1.0


def test_uneven_n_transitions_shortens_the_last_episode() -> None:
    data = collect_transitions(MountainCarPhysics(), n_transitions=250, episode_length=100)
    assert len(data) == 250 and data.frame.groupby("episode").size().tolist() == [100, 100, 50]


def test_physics_kwargs_pass_through_to_env_kwargs() -> None:
    strong = collect_transitions("gprl/MountainCar-v0", seed=0, force_scale=5.0, **SMALL)
    assert strong.env_kwargs["force_scale"] == 5.0
    assert strong != collect_transitions("gprl/MountainCar-v0", seed=0, **SMALL)


def test_aliases_and_env_instances_give_the_same_data_as_the_physics() -> None:
    by_physics = collect_transitions(CartPolePhysics(), seed=1, **SMALL)
    assert collect_transitions("cart-pole", seed=1, **SMALL) == by_physics
    assert collect_transitions(CartPoleEnv(), seed=1, **SMALL) == by_physics


def test_other_gymnasium_envs_are_collected_with_generic_names() -> None:
    data = collect_transitions("Pendulum-v1", n_transitions=250, episode_length=100, seed=0)
    assert data.state_names == ("x0", "x1", "x2") and data.action_names == ("a0",)
    assert data.benchmark == "Pendulum-v1" and data.action_low == (-2.0,) and len(data) == 250
    assert data == collect_transitions("Pendulum-v1", n_transitions=250, episode_length=100, seed=0)


PENDULUM_NAMES = {"state_names": ("cos_theta", "sin_theta", "theta_dot"), "action_names": ("torque",)}


def test_gymnasium_variables_can_be_named_without_changing_the_data() -> None:
    options = {"n_transitions": 120, "episode_length": 60, "seed": 0}
    named = collect_transitions("Pendulum-v1", **PENDULUM_NAMES, **options)
    plain = collect_transitions("Pendulum-v1", **options)
    assert named.state_names == PENDULUM_NAMES["state_names"] and named.action_names == ("torque",)
    np.testing.assert_array_equal(named.frame.to_numpy(), plain.frame.to_numpy())


def test_state_names_must_name_every_observation_element() -> None:
    with pytest.raises(ValueError, match=re.escape("state_names must name all 3 variables of")):
        collect_transitions("Pendulum-v1", n_transitions=10, state_names=("cos_theta", "sin_theta"))


@pytest.mark.parametrize("bad", ["cos(theta)", "if", "2theta"], ids=["call", "grammar-word", "digit"])
def test_state_names_must_be_usable_in_a_policy_expression(bad: str) -> None:
    with pytest.raises(ValueError, match=re.escape(f"got [{bad!r}] in")):
        collect_transitions("Pendulum-v1", n_transitions=10, state_names=(bad, "s", "t"))


def test_action_names_must_be_a_sequence_of_strings() -> None:
    with pytest.raises(TypeError, match=re.escape("action_names must be a sequence of strings, got 'torque'")):
        collect_transitions("Pendulum-v1", n_transitions=10, action_names="torque")


def test_names_are_refused_for_benchmarks_that_name_their_own_variables() -> None:
    with pytest.raises(ValueError, match=re.escape("state_names only apply to gymnasium envs")):
        collect_transitions("cart-pole", n_transitions=10, state_names=("a", "b", "c", "d"))


def test_unknown_action_process_is_rejected() -> None:
    with pytest.raises(
        ValueError,
        match=re.escape("action_process must be one of ['iid', 'random_walk'], got 'brownian'"),
    ):
        collect_transitions(CartPolePhysics(), action_process="brownian")


def test_constructor_arguments_are_rejected_for_a_built_env() -> None:
    with pytest.raises(
        TypeError, match=re.escape("constructor arguments ['force_scale'] only apply")
    ):
        collect_transitions(CartPoleEnv(), force_scale=5.0)


# ------------------------------------------------------------------ Industrial Benchmark
@pytest.fixture(scope="module")
def industrial_benchmark_data() -> Transitions:
    return collect_transitions(
        "gprl/IndustrialBenchmark-v0",
        n_transitions=100,
        episode_length=50,
        setpoints=(10, 100),
        seed=3,
    )


def test_industrial_benchmark_data_has_the_observation_columns_and_history(
    industrial_benchmark_data: Transitions,
) -> None:
    data = industrial_benchmark_data
    assert data.state_names == ("p", "v", "g", "h", "f", "c")
    assert data.action_names == ("delta_v", "delta_g", "delta_h") and data.history == 30
    assert data.benchmark == get_benchmark("industrial-benchmark").id
    assert data.frame.groupby("episode")["state_p"].unique().map(list).tolist() == [[10.0], [100.0]]
    assert data.history_windows().shape == (100, 30, 6) and chained(data)


def test_industrial_benchmark_reward_is_minus_c_minus_three_f(
    industrial_benchmark_data: Transitions,
) -> None:
    frame = industrial_benchmark_data.frame
    np.testing.assert_allclose(
        frame["reward"], -frame["next_state_c"] - 3 * frame["next_state_f"], rtol=1e-12
    )


def test_industrial_benchmark_data_is_reproducible(industrial_benchmark_data: Transitions) -> None:
    options = {"n_transitions": 100, "episode_length": 50, "setpoints": (10, 100)}
    assert (
        collect_transitions("industrial-benchmark", seed=3, **options) == industrial_benchmark_data
    )
    assert (
        collect_transitions("industrial-benchmark", seed=4, **options) != industrial_benchmark_data
    )


def test_an_industrial_benchmark_instance_points_to_the_id() -> None:
    from gprl.envs.industrial_benchmark import IndustrialBenchmarkEnv

    with pytest.raises(TypeError, match=re.escape("pass the name 'industrial-benchmark'")):
        collect_transitions(IndustrialBenchmarkEnv(setpoint=50))
