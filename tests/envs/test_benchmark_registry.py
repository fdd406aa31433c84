"""Tests for gprl/envs/registry.py: what a benchmark name means, resolved without importing files' names."""

from __future__ import annotations

import re

import gymnasium
import pytest

from gprl.envs import CartPolePhysics, make_physics
from gprl.envs.registry import Benchmark, benchmark_names, get_benchmark, register_benchmark
from gprl.exceptions import UnknownNameError


@pytest.mark.parametrize("env_id", benchmark_names())
def test_gprl_ids_are_registered_without_a_gymnasium_time_limit(env_id):
    env = gymnasium.make(env_id)
    assert env.spec.max_episode_steps is None  # the envs truncate themselves at their horizon
    env.close()


@pytest.mark.parametrize(
    ("name", "expected"),
    [("cart-pole", "gprl/CartPole-v0"), ("gprl/MountainCar-v0", "gprl/MountainCar-v0"), ("Pendulum-v1", "Pendulum-v1")],
    ids=["alias", "gprl-id", "gymnasium-id"],
)
def test_aliases_gprl_ids_and_gymnasium_ids_resolve(name, expected):
    assert get_benchmark(name).id == expected


def test_the_paper_benchmarks_carry_their_settings():
    mountain_car, cart_pole, industrial = (get_benchmark(n) for n in ("mountain-car", "cart-pole", "industrial-benchmark"))
    assert (mountain_car.horizon, mountain_car.gamma, mountain_car.absorbing) == (200, 0.985, "success")
    assert (cart_pole.horizon, cart_pole.gamma, cart_pole.absorbing) == (100, 0.97, "failure")
    assert (industrial.history, industrial.per_step, industrial.world_model) == (30, True, "recurrent")
    assert industrial.evaluation_protocols == ("data",) and industrial.kind == "industrial"
    assert cart_pole.success_rate(0.25) == 0.75 and mountain_car.success_rate(0.25) == 0.25


def test_a_gymnasium_env_gets_an_entry_from_its_spec_and_the_users_settings():
    pendulum = get_benchmark("Pendulum-v1")
    assert (pendulum.kind, pendulum.horizon, pendulum.gamma, pendulum.reward) == ("gymnasium", 200, None, "learned")
    with pytest.raises(ValueError, match=re.escape("pass gamma=... in Python or --gamma on the command line")):
        pendulum.checked_gamma()
    named = get_benchmark("Pendulum-v1", horizon=50, gamma=0.9, state_names=("c", "s", "w"))
    assert (named.horizon, named.checked_gamma(), named.state_names) == (50, 0.9, ("c", "s", "w"))


def test_settings_of_a_gprl_benchmark_cannot_be_overridden_by_name():
    with pytest.raises(ValueError, match="only apply to other gymnasium envs"):
        get_benchmark("cart-pole", gamma=0.5)


def test_unknown_benchmark_suggests_the_closest_name():
    with pytest.raises(UnknownNameError, match=re.escape("Did you mean 'cart-pole'")):
        get_benchmark("cart-pol")


def test_a_module_named_in_a_file_is_never_imported(tmp_path, monkeypatch):
    (tmp_path / "planted_envs.py").write_text("raise SystemExit('imported!')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(UnknownNameError, match="gprl never imports what a file names"):
        get_benchmark("planted_envs:Zen-v0")


def test_a_module_a_user_names_is_imported_to_register_its_env(tmp_path, monkeypatch):
    (tmp_path / "my_envs.py").write_text(
        "import gymnasium\n"
        "if 'MyPendulum-v0' not in gymnasium.registry:\n"
        "    gymnasium.register('MyPendulum-v0', entry_point='gymnasium.envs.classic_control:PendulumEnv',"
        " max_episode_steps=77)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert get_benchmark("my_envs:MyPendulum-v0", allow_import=True).horizon == 77


def test_a_user_benchmark_can_be_registered_once():
    entry = register_benchmark(Benchmark(id="Pendulum-v1-test-entry", aliases=("test-pendulum",), horizon=10, gamma=0.9))
    assert get_benchmark("test-pendulum") is entry
    with pytest.raises(ValueError, match="already registered"):
        register_benchmark(Benchmark(id="Pendulum-v1-test-entry"))


def test_make_physics_builds_the_physics_with_arguments():
    assert make_physics("cart-pole", dt=0.02) == CartPolePhysics(dt=0.02)


def test_make_physics_refuses_benchmarks_without_pure_physics():
    with pytest.raises(UnknownNameError, match="no pure physics"):
        make_physics("industrial-benchmark")
    with pytest.raises(UnknownNameError, match=re.escape("no pure physics")):
        make_physics("Pendulum-v1")
    with pytest.raises(UnknownNameError, match=re.escape("Did you mean 'gprl/CartPole-v0'")):
        make_physics("gprl/CartPole-v1")
