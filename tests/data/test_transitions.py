"""Tests of gprl.data.transitions: splits and subsets by episode, history windows."""

from __future__ import annotations

import re

import pytest

from gprl.data import Transitions


# ------------------------------------------------------------ splits and subsets
def test_split_keeps_whole_episodes_in_one_set(mountain_car_data: Transitions) -> None:
    parts = mountain_car_data.split(seed=0)
    episode_sets = [set(part.episode_ids.tolist()) for part in parts]
    assert [len(episodes) for episodes in episode_sets] == [80, 10, 10]
    assert set.union(*episode_sets) == set(range(100)) and sum(len(s) for s in episode_sets) == 100
    assert [len(part) for part in parts] == [8000, 1000, 1000]


def test_split_is_reproducible_and_depends_on_the_seed(mountain_car_data: Transitions) -> None:
    first = mountain_car_data.split(seed=0)
    assert [p.episode_ids.tolist() for p in first] == [
        p.episode_ids.tolist() for p in mountain_car_data.split(seed=0)
    ]
    assert first[1].episode_ids.tolist() != mountain_car_data.split(seed=1)[1].episode_ids.tolist()


@pytest.mark.parametrize(
    ("fractions", "message"),
    [
        ((0.5, 0.6), "fractions must sum to 1"),
        ((1.0, 0.0), "every fraction must be positive"),
        ((1.0,), "at least two sets"),
    ],
    ids=["sum", "zero", "one-set"],
)
def test_split_rejects_bad_fractions(
    tiny_transitions: Transitions, fractions: tuple[float, ...], message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        tiny_transitions.split(fractions)


def test_split_needs_an_episode_per_set(tiny_transitions: Transitions) -> None:
    with pytest.raises(
        ValueError, match=re.escape("cannot split 2 episode(s) into 3 non-empty sets")
    ):
        tiny_transitions.split()


def test_subset_rejects_unknown_episodes(tiny_transitions: Transitions) -> None:
    with pytest.raises(ValueError, match=re.escape("episode ids [7] are not in this data set")):
        tiny_transitions.subset([1, 7])


# ------------------------------------------------------------ history windows
def test_history_windows_look_back_within_the_episode(tiny_transitions: Transitions) -> None:
    windows = tiny_transitions.history_windows(3)[:, :, 0]  # the x column
    assert windows.tolist() == [[0, 0, 0], [1, 0, 0], [2, 1, 0], [5, 5, 5], [6, 5, 5], [7, 6, 5]]


def test_next_history_windows_shift_in_the_next_state(tiny_transitions: Transitions) -> None:
    windows = tiny_transitions.next_history_windows(3)[:, :, 0]
    assert windows.tolist() == [[1, 0, 0], [2, 1, 0], [3, 2, 1], [6, 5, 5], [7, 6, 5], [8, 7, 6]]


def test_history_windows_need_a_history_for_markov_data(tiny_transitions: Transitions) -> None:
    with pytest.raises(
        ValueError, match=re.escape("history must be a positive number of steps, got 0")
    ):
        tiny_transitions.history_windows()
