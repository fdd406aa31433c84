"""Twin rows: the groups a rollout steps once are exactly the rows with one start state and one action history."""

from __future__ import annotations

import numpy as np
import pytest

from gprl.search import programs
from gprl.search.twin_rows import TwinRows, gather_rows

pytestmark = pytest.mark.skipif(not programs.available(), reason="twin rows need numba")


def _classes(starts: np.ndarray, histories: list[tuple]) -> list[frozenset]:
    by_key: dict[tuple, set] = {}
    for row, key in enumerate(zip(starts.tolist(), histories)):
        by_key.setdefault(key, set()).add(row)
    return sorted(frozenset(rows) for rows in by_key.values())


def test_groups_are_the_rows_with_one_start_state_and_one_action_history_through_steps_and_compactions():
    rng = np.random.default_rng(4)
    n_policies, n_start, n_actions = 40, 3, 2
    alphabet = np.array([0.0, -0.0, 0.5, -1.0, 1.0], dtype=np.float32)  # -0.0 and 0.0 differ in a bit: apart
    twins = TwinRows(n_policies * n_start, n_start)
    starts = np.arange(n_policies * n_start) % n_start
    histories: list[tuple] = [()] * len(starts)
    for step in range(8):
        # few distinct actions, so that groups of many rows form, split and persist
        actions = alphabet[rng.integers(0, 2 if step < 4 else len(alphabet), size=(len(starts), n_actions))]
        leaders = twins.regroup(actions)
        histories = [history + tuple(actions[row].view(np.int32).tolist()) for row, history in enumerate(histories)]
        leader = twins.leader
        assert np.array_equal(leaders, np.flatnonzero(leader == np.arange(len(leader))))
        assert np.array_equal(leader[leader], leader)  # everyone follows a leader
        assert np.array_equal(leaders[twins.source], leader)  # source: the leader's position among the leaders
        groups = sorted(frozenset(np.flatnonzero(leader == head).tolist()) for head in leaders)
        assert groups == _classes(starts, histories)
        keep = rng.random(len(starts)) < 0.85  # rows leave, leaders among them: their groups elect a new one
        twins.keep(keep)
        starts = starts[keep]
        histories = [history for history, kept in zip(histories, keep) if kept]
        leader = twins.leader
        assert np.array_equal(leader[leader], leader)
        assert sorted(frozenset(np.flatnonzero(leader == head).tolist()) for head in np.unique(leader)) == \
            _classes(starts, histories)


def test_gathered_rows_are_numpys_fancy_indexing_of_any_row_shape():
    rng = np.random.default_rng(0)
    for values in (rng.normal(size=(50, 7)).astype(np.float32), rng.normal(size=50), rng.random(50) < 0.5):
        index = rng.integers(0, 50, size=80)
        assert np.array_equal(gather_rows(values, index), values[index])
        out = np.empty((80,) + values.shape[1:], dtype=values.dtype)
        assert gather_rows(values, index, out) is out and np.array_equal(out, values[index])
