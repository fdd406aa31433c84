"""Real-task evaluation of fronts and single policies (gprl.evaluation)."""

from __future__ import annotations

import numpy as np
import pytest

import gprl
from gprl.envs.ib_starts import industrial_benchmark_starts, rollout_industrial_benchmark
from gprl.policy import Policy


def mc_policy(text: str) -> Policy:
    return Policy.from_strings(text, ["rho", "rho_dot"], action_low=-1.0, action_high=1.0)


def front_of(*policies: Policy) -> gprl.ParetoFront:
    """A front of the given policies at complexities 1, 2, ... (model returns unknown)."""
    entries = tuple(gprl.FrontEntry(index + 1, float("nan"), policy) for index, policy in enumerate(policies))
    first = policies[0]
    return gprl.ParetoFront(entries, benchmark=None, variables=first.base_variable_names,
                            actions=first.action_names, action_low=first.action_low,
                            action_high=first.action_high)


def test_bang_bang_reaches_the_goal_from_every_start_and_matches_the_spec_return():
    bang_bang = mc_policy("if(rho_dot > 0, 1, 0 - 1)")
    scores = gprl.evaluate(bang_bang, "mountain-car", n_start_states=300, seed=1)
    assert scores.loc[0, "success_rate"] == 1.0
    assert scores.loc[0, "real_return"] == pytest.approx(-42.2, abs=0.6)


def test_doing_nothing_never_reaches_the_goal():
    scores = gprl.evaluate(mc_policy("0"), "mountain-car", n_start_states=100, seed=1)
    assert scores.loc[0, "success_rate"] < 0.05
    assert scores.loc[0, "real_return"] < -60


def test_cart_pole_success_means_never_failing():
    data = gprl.collect_transitions("cart-pole", 2000, seed=0)
    policy = Policy.from_strings("8.3385*theta + 2.1954*theta_dot + 0.737*rho + 1.2783*rho_dot",
                                 data.state_names, action_low=-1.0, action_high=1.0)
    idle = Policy.from_strings("0", data.state_names, action_low=-1.0, action_high=1.0)
    scores = gprl.evaluate(front_of(idle, policy), "cart-pole", n_start_states=200, seed=2)
    assert scores["complexity"].tolist() == [1, 2]
    assert scores.loc[1, "success_rate"] > 0.5 > scores.loc[0, "success_rate"]
    assert scores.loc[1, "real_return"] > scores.loc[0, "real_return"]


def test_data_protocol_without_transitions_is_refused():
    with pytest.raises(ValueError, match="needs the transitions"):
        gprl.evaluate(mc_policy("rho_dot"), "mountain-car", start_states="data")


def test_anything_but_a_front_or_a_policy_is_refused_with_what_to_pass():
    with pytest.raises(TypeError, match="takes a ParetoFront .* or a Policy, got list"):
        gprl.evaluate([mc_policy("rho_dot")], "mountain-car")


def test_a_gymnasium_env_is_scored_on_the_env_itself():
    names = ["cos_theta", "sin_theta", "theta_dot"]
    push = Policy.from_strings("2", names, action_low=-2.0, action_high=2.0)
    idle = Policy.from_strings("0", names, action_low=-2.0, action_high=2.0)
    scores = gprl.evaluate(front_of(idle, push), "Pendulum-v1", n_start_states=5, gamma=1.0, seed=0)
    again = gprl.evaluate(front_of(idle, push), "Pendulum-v1", n_start_states=5, gamma=1.0, seed=0)
    assert scores.equals(again)  # the same reset seeds for the same seed
    assert np.isnan(scores["success_rate"]).all()
    assert (scores["real_return"] < 0).all()  # Pendulum's reward is a cost
    assert scores.loc[0, "real_return"] != scores.loc[1, "real_return"]
    with pytest.raises(ValueError, match="pass gamma"):
        gprl.evaluate(idle, "Pendulum-v1", n_start_states=1)
    with pytest.raises(ValueError, match="cannot start an episode in a given state"):
        gprl.evaluate(idle, "Pendulum-v1", start_states="data", transitions=object(), gamma=1.0)


def test_industrial_benchmark_rollouts_are_reproducible_and_per_step():
    starts = industrial_benchmark_starts(2, history=3, rng=np.random.default_rng(0), max_extra_warmup=5)
    names = ["p", "v", "g", "h", "f", "c"]
    policy = Policy.from_strings(["0 - 1", "0", "tanh(h_0 - h_2)"], names, action_low=-1.0, action_high=1.0, history=3)
    first = rollout_industrial_benchmark(policy, starts, horizon=10)
    second = rollout_industrial_benchmark(policy, starts, horizon=10)
    np.testing.assert_array_equal(first, second)
    assert first.shape == (2,) and np.all(first < 0) and np.all(first > -1000)


def test_industrial_benchmark_policies_in_worker_processes_score_as_in_one_process():
    from gprl.envs.ib_starts import rollout_industrial_benchmark_many

    import functools

    starts = functools.partial(industrial_benchmark_starts, 3, history=3, rng=np.random.default_rng(1),
                               max_extra_warmup=5)
    names = ["p", "v", "g", "h", "f", "c"]
    policies = [Policy.from_strings([f"{gain} * (p_0 - v_1)", "0 - 1", f"tanh(h_0 - {gain} * h_2)"], names,
                                    action_low=-1.0, action_high=1.0, history=3) for gain in (0.01, 0.1, 1.0)]
    finished = []
    sequential = rollout_industrial_benchmark_many(policies, starts, horizon=8, workers=1)
    parallel = rollout_industrial_benchmark_many(policies, starts, horizon=8, workers=2, on_done=finished.append)
    assert len(parallel) == 3 and sum(finished) == 3
    for one, other in zip(sequential, parallel):
        np.testing.assert_array_equal(one, other)  # bit for bit: every rollout starts from its own snapshot
    assert len({float(values.mean()) for values in sequential}) == 3  # the policies do differ
    with pytest.raises(ValueError, match="workers must be a positive int"):
        rollout_industrial_benchmark_many(policies, starts, horizon=8, workers=0)


def test_the_papers_other_discount_reading_comes_from_the_same_rollouts():
    policy = gprl.Policy.from_strings("rho_dot", ("rho", "rho_dot"), action_low=-1.0, action_high=1.0)
    both = gprl.evaluate(policy, "mountain-car", n_start_states=50, seed=3, quality=0.05)
    formula = gprl.evaluate(policy, "mountain-car", n_start_states=50, seed=3, gamma=0.05 ** (1 / 199))
    stated = gprl.evaluate(policy, "mountain-car", n_start_states=50, seed=3)
    assert both["real_return_quality"][0] == pytest.approx(formula["real_return"][0], rel=1e-12)
    assert both["real_return"][0] == stated["real_return"][0]
    assert "real_return_quality" not in stated.columns
