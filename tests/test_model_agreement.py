"""The policy-ranking check of a world model against the real Industrial Benchmark."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

from gprl.envs.ib_starts import industrial_benchmark_starts, industrial_benchmark_trajectories, rollout_industrial_benchmark
from gprl.model_agreement import OpenLoopActions, diverse_policies, model_costs, policy_agreement
from gprl.models.base import StepResult

NORMALIZATION = {"mean": dict.fromkeys("pvghfc", 50.0), "std": dict.fromkeys("pvghfc", 20.0)}


class ActionCostModel:
    """A history-model double: windows shift, the cost is 100 + 10 * (sum of the actions)."""

    history = 3

    def step(self, windows: torch.Tensor, actions: torch.Tensor) -> StepResult:
        shifted = torch.cat([windows[:, :1], windows[:, :-1]], dim=1)
        return StepResult(shifted, -(100.0 + 10.0 * actions.sum(1)), torch.zeros(len(windows), dtype=torch.bool))


def test_open_loop_actions_replay_their_sequence_once():
    actions = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    policy = OpenLoopActions(actions)
    assert [policy(np.zeros((2, 18)))[1, 0] for _ in range(3)] == [9.0, 12.0, 15.0]
    with pytest.raises(RuntimeError, match="cover 3 steps"):
        policy(np.zeros((2, 18)))


def test_model_costs_are_mean_costs_per_step_of_each_policy():
    windows = np.zeros((4, 3, 6))
    ones = OpenLoopActions(np.full((4, 5, 3), 0.5))
    costs = model_costs(ActionCostModel(), [ones, lambda inputs: np.zeros((len(inputs), 3))], windows, horizon=5)
    np.testing.assert_allclose(costs, [115.0, 100.0])


def test_policies_rolled_out_side_by_side_cost_what_each_costs_alone():
    windows = np.random.default_rng(0).normal(size=(4, 3, 6))
    policies = [lambda inputs, k=k: np.tanh(k * inputs[:, :3] + inputs[:, 6:9]) for k in range(5)]
    alone = [model_costs(ActionCostModel(), [policy], windows, horizon=4)[0] for policy in policies]
    for max_rows in (8, 4096):  # two policies a batch (and a last one alone), or all at once
        np.testing.assert_allclose(model_costs(ActionCostModel(), policies, windows, horizon=4, max_rows=max_rows),
                                   alone, rtol=1e-6)


def test_the_policy_set_holds_every_kind_and_is_reproducible():
    first = diverse_policies(NORMALIZATION, n_starts=2, horizon=4, n_grow=5, history=3)
    second = diverse_policies(NORMALIZATION, n_starts=2, horizon=4, n_grow=5, history=3)
    assert [item.kind for item in first].count("set_point") == 8 and len(first) == 2 + 8 + 5
    assert [str(item.policy) for item in first] == [str(item.policy) for item in second]


def test_agreement_compares_the_models_costs_with_the_real_plants_from_the_same_branch_points():
    table, summary = policy_agreement(ActionCostModel(), NORMALIZATION, n_starts=3, horizon=6, n_grow=3, workers=1)
    assert len(table) == summary["n_policies"] == 13
    zero = table[table["kind"] == "zero"].iloc[0]
    assert zero["model_cost"] == pytest.approx(100.0)
    # The real side is the plant itself: the same starts and policy give the same cost.
    starts = industrial_benchmark_starts(3, history=3, rng=np.random.default_rng(7_000))
    policy = diverse_policies(NORMALIZATION, n_starts=3, horizon=6, n_grow=3, history=3)[0].policy
    assert zero["real_cost"] == pytest.approx(-rollout_industrial_benchmark(policy, starts, 6).mean(), rel=1e-12)
    assert -1.0 <= summary["spearman"] <= 1.0 and summary["median_relative_error"] > 0
    assert summary["rmse_c_step_6"] > 0  # the double predicts no change at all


def test_real_trajectories_refuse_actions_of_the_wrong_shape():
    starts = industrial_benchmark_starts(2, history=3, rng=np.random.default_rng(0), max_extra_warmup=2)
    assert industrial_benchmark_trajectories(starts, np.zeros((2, 4, 3))).shape == (2, 4, 6)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, T, 3\)"):
        industrial_benchmark_trajectories(starts, np.zeros((3, 4, 3)))
