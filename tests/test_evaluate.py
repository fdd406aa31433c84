"""Real-dynamics evaluation of fronts."""

from __future__ import annotations

import numpy as np
import pytest

import gprl
from gprl.envs.ib_starts import industrial_benchmark_starts, rollout_industrial_benchmark
from gprl.policy import Policy


def mc_policy(text: str) -> Policy:
    return Policy.from_strings(text, ["rho", "rho_dot"], action_low=-1.0, action_high=1.0)


class Entry:
    def __init__(self, policy, complexity, model_return=float("nan")):
        self.policy, self.complexity, self.model_return = policy, complexity, model_return


def test_bang_bang_reaches_the_goal_from_every_start_and_matches_the_spec_return():
    bang_bang = mc_policy("if(rho_dot > 0, 1, 0 - 1)")
    scores = gprl.evaluate([Entry(bang_bang, 7)], "mountain-car", n_start_states=300, seed=1)
    assert scores.loc[0, "success_rate"] == 1.0
    assert scores.loc[0, "real_return"] == pytest.approx(-42.2, abs=0.6)


def test_doing_nothing_never_reaches_the_goal():
    scores = gprl.evaluate([Entry(mc_policy("0"), 1)], "mountain-car", n_start_states=100, seed=1)
    assert scores.loc[0, "success_rate"] < 0.05
    assert scores.loc[0, "real_return"] < -60


def test_cart_pole_success_means_never_failing():
    data = gprl.collect_transitions("cart-pole", 2000, seed=0)
    policy = Policy.from_strings("8.3385*theta + 2.1954*theta_dot + 0.737*rho + 1.2783*rho_dot",
                                 data.state_names, action_low=-1.0, action_high=1.0)
    lqr = gprl.evaluate([Entry(policy, 15)], "cart-pole", n_start_states=200, seed=2)
    idle = gprl.evaluate([Entry(Policy.from_strings("0", data.state_names, action_low=-1.0, action_high=1.0), 1)],
                         "cart-pole", n_start_states=200, seed=2)
    assert lqr.loc[0, "success_rate"] > 0.5 > idle.loc[0, "success_rate"]
    assert lqr.loc[0, "real_return"] > idle.loc[0, "real_return"]


def test_data_protocol_without_transitions_is_refused():
    with pytest.raises(ValueError, match="needs the transitions"):
        gprl.evaluate([Entry(mc_policy("rho_dot"), 1)], "mountain-car", start_states="data")


def test_industrial_benchmark_rollouts_are_reproducible_and_per_step():
    starts = industrial_benchmark_starts(2, history=3, rng=np.random.default_rng(0), max_extra_warmup=5)
    names = ["p", "v", "g", "h", "f", "c"]
    policy = Policy.from_strings(["0 - 1", "0", "tanh(h_0 - h_2)"], names, action_low=-1.0, action_high=1.0, history=3)
    first = rollout_industrial_benchmark(policy, starts, horizon=10)
    second = rollout_industrial_benchmark(policy, starts, horizon=10)
    np.testing.assert_array_equal(first, second)
    assert first.shape == (2,) and np.all(first < 0) and np.all(first > -1000)
