"""The ensemble world-model plugin and the member returns it puts on every front entry.

What matters: the members really differ (bootstrap), ``step`` combines them as documented
(mean state with the task's reward; per-row worst member), a saved ensemble loads back
identical and a file cannot make it open unbounded member directories, and after a search
every front entry carries its return on each member -- the same numbers a direct rollout
on that member gives -- which survive front.json and show in the tables.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import gprl
from gprl.models import load_model, make
from gprl.search.fitness import ModelReturn
from gprl_plugins.ensemble import EnsembleWorldModel


@pytest.fixture(scope="module")
def data():
    return gprl.collect_transitions("gprl/CartPole-v0", 3000, seed=0, progress=False)


@pytest.fixture(scope="module")
def ensemble(data):
    return make("ensemble", n_members=3, max_epochs=4, progress=False).fit(data)


def batch(data, n=64):
    return (torch.as_tensor(data.states[:n], dtype=torch.float32), torch.as_tensor(data.actions[:n], dtype=torch.float32))


def test_members_differ_and_step_combines_them_as_documented(ensemble, data) -> None:
    states, actions = batch(data)
    steps = [member.step(states, actions) for member in ensemble.members]
    assert not torch.equal(steps[0].next_states, steps[1].next_states)  # different resamples and seeds
    mean = ensemble.step(states, actions)
    expected = torch.stack([step.next_states for step in steps]).mean(0)
    assert torch.equal(mean.next_states, expected)
    assert torch.equal(mean.rewards, torch.as_tensor(ensemble.physics_.reward(expected)).float())
    pessimistic = EnsembleWorldModel(n_members=3, fitness="pessimistic")
    pessimistic._set_members(ensemble.members)
    worst = pessimistic.step(states, actions)
    rewards = torch.stack([step.rewards for step in steps])
    assert torch.equal(worst.rewards, rewards.min(0).values)
    picked = rewards.argmin(0)
    for row in range(len(states)):
        assert torch.equal(worst.next_states[row], steps[int(picked[row])].next_states[row])


def test_a_saved_ensemble_loads_identical_and_its_size_is_bounded(ensemble, data, tmp_path) -> None:
    states, actions = batch(data)
    ensemble.save(tmp_path / "model")
    loaded = load_model(tmp_path / "model")
    assert isinstance(loaded, EnsembleWorldModel) and len(loaded.members) == 3
    assert torch.equal(loaded.step(states, actions).next_states, ensemble.step(states, actions).next_states)
    metadata = json.loads((tmp_path / "model" / "model.json").read_text())
    metadata["parameters"]["n_members"] = 10**6
    (tmp_path / "model" / "model.json").write_text(json.dumps(metadata))
    with pytest.raises(ValueError, match="n_members must be an int from 2 to 64, got 1000000"):
        load_model(tmp_path / "model")


def test_every_front_entry_carries_its_return_on_each_member(ensemble, data, tmp_path) -> None:
    search = gprl.GPRL(population_size=40, n_generations=2, n_start_states=40, start_states="data", seed=1,
                       progress=False).fit(ensemble, data)
    front = search.pareto_front_
    assert front.has_member_returns and all(len(entry.member_returns) == 3 for entry in front)
    for k, member in enumerate(ensemble.members):  # the same numbers as a direct rollout on member k
        direct = ModelReturn(member, search.start_states_, primitive_set=search.primitive_set_, horizon=100,
                             gamma=front.fitness_info["gamma"], cache=False)
        values = direct([list(entry.trees) for entry in front])
        assert values.tolist() == [entry.member_returns[k] for entry in front]
    spreads = [entry.member_spread for entry in front]
    assert all(spread >= 0 for spread in spreads) and any(spread > 0 for spread in spreads)
    assert "member_spread" in front.table() and "member_spread" in front.to_frame()
    front.save(tmp_path / "front.json")
    loaded = gprl.load_front(tmp_path / "front.json")
    assert loaded == front and loaded.entries[0].member_returns == front.entries[0].member_returns


@pytest.mark.parametrize("value, message", [
    ("many", "entries[0].member_returns must be a list of 1 to 256 numbers, got str"),
    ([0.5] * 257, "entries[0].member_returns must be a list of 1 to 256 numbers, got 257"),
    ([1.0, "x"], "entries[0].member_returns[1] must be a finite number, got 'x'"),
    ([1.0, True], "entries[0].member_returns[1] must be a finite number"),
])
def test_a_bad_member_returns_field_is_refused_by_name(tmp_path, value, message) -> None:
    front = gprl.ParetoFront((gprl.FrontEntry(1, -1.0, gprl.Policy.from_strings(
        "x", ["x"], action_low=-1, action_high=1), member_returns=(-1.0, -2.0)),), benchmark=None, variables=("x",),
        actions=("a",), action_low=(-1.0,), action_high=(1.0,))
    front.save(tmp_path / "front.json")
    document = json.loads((tmp_path / "front.json").read_text())
    document["entries"][0]["member_returns"] = value
    (tmp_path / "front.json").write_text(json.dumps(document))
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        gprl.load_front(tmp_path / "front.json")
