"""Tests of gprl.data.start_states: the one sampler of the search and the evaluation."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from gprl.data import START_STATE_PROTOCOLS, Transitions, sample_start_states
from gprl.envs.cart_pole import CartPolePhysics


def test_the_initial_protocol_draws_from_the_physics_start_distribution() -> None:
    physics = CartPolePhysics()
    starts = sample_start_states("initial", physics=physics, n=50, rng=3)
    np.testing.assert_array_equal(starts, physics.sample_initial(np.random.default_rng(3), 50))


def test_the_data_protocol_draws_distinct_rows_while_the_data_allow(
    tiny_transitions: Transitions,
) -> None:
    for n in (4, len(tiny_transitions)):
        states = sample_start_states("data", transitions=tiny_transitions, n=n, rng=0)
        assert len(set(states[:, 0].tolist())) == n  # the tiny data's x values are all distinct
        assert set(states[:, 0].tolist()) <= set(tiny_transitions.states[:, 0].tolist())


def test_the_data_protocol_is_one_choice_over_the_rows(tiny_transitions: Transitions) -> None:
    # The search's start states (and so its fronts) depend on exactly this draw.
    rows = np.random.default_rng(9).choice(len(tiny_transitions), size=4, replace=False)
    states = sample_start_states("data", transitions=tiny_transitions, n=4, rng=9)
    np.testing.assert_array_equal(states, tiny_transitions.states[rows])


def test_more_start_states_than_rows_repeat_data_rows(tiny_transitions: Transitions) -> None:
    states = sample_start_states("data", transitions=tiny_transitions, n=50, rng=0)
    assert states.shape == (50, 2) and set(states[:, 0]) <= {0.0, 1.0, 2.0, 5.0, 6.0, 7.0}


def test_history_data_give_windows(tiny_transitions: Transitions) -> None:
    history_data = dataclasses.replace(tiny_transitions, history=2)
    windows = sample_start_states("data", transitions=history_data, n=4, rng=0)
    assert windows.shape == (4, 2, 2)
    np.testing.assert_array_equal(
        windows, sample_start_states("data", transitions=tiny_transitions, n=4, rng=0, history=2)
    )
    markov = sample_start_states("data", transitions=history_data, n=4, rng=0, history=0)
    assert markov.shape == (4, 2)


def test_the_search_and_the_evaluation_draw_through_the_same_sampler() -> None:
    import gprl.evaluation
    import gprl.search.loop

    assert gprl.evaluation.sample_start_states is sample_start_states
    assert gprl.search.loop.sample_start_states is sample_start_states


def test_the_search_and_the_evaluation_draw_the_same_states_from_the_same_generator() -> None:
    from gprl import GPRL, collect_transitions
    from gprl.models.true_dynamics import TrueDynamicsModel

    data = collect_transitions("cart-pole", n_transitions=200, episode_length=100, seed=0)
    search = GPRL(
        population_size=4, n_generations=1, n_start_states=16, horizon=5, start_states="data", seed=3
    ).fit(TrueDynamicsModel("cart-pole"), data)
    # The search seeds its start states from the first draw of its own generator.
    start_seed = np.random.default_rng(3).integers(2**63)
    # gprl.evaluation draws with exactly this call (the first test checks it is the same function).
    evaluated = sample_start_states("data", n=16, rng=np.random.default_rng(start_seed), physics=CartPolePhysics(),
                                    transitions=data, history=0)
    np.testing.assert_array_equal(search.start_states_, evaluated)


def test_initial_without_physics_points_to_the_data_protocol(tiny_transitions: Transitions) -> None:
    with pytest.raises(ValueError, match=re.escape('start_states="data" (--start-states data')) as raised:
        sample_start_states("initial", transitions=tiny_transitions, n=5, rng=0)
    assert "gprl fit --benchmark NAME" in str(raised.value)  # an option the command line has


def test_data_without_transitions_asks_for_them() -> None:
    with pytest.raises(ValueError, match=re.escape("pass transitions=...")):
        sample_start_states("data", physics=CartPolePhysics(), n=5, rng=0)


def test_initial_refuses_a_history() -> None:
    with pytest.raises(ValueError, match=re.escape("gives single states but history=30")):
        sample_start_states("initial", physics=CartPolePhysics(), n=5, rng=0, history=30)


@pytest.mark.parametrize("n", [0, -1, 2.0, True], ids=["zero", "negative", "float", "bool"])
def test_n_must_be_a_positive_int(tiny_transitions: Transitions, n: object) -> None:
    with pytest.raises(ValueError, match=re.escape(f"n must be a positive int, got {n!r}")):
        sample_start_states("data", transitions=tiny_transitions, n=n, rng=0)


def test_an_unknown_protocol_names_the_known_ones(tiny_transitions: Transitions) -> None:
    with pytest.raises(ValueError, match=re.escape("protocol must be one of initial, data, got 'random'")):
        sample_start_states("random", transitions=tiny_transitions, n=5, rng=0)
    assert START_STATE_PROTOCOLS == ("initial", "data")
