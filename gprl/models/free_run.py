"""Training data for free-running rollouts: a warm-up window, then recorded actions and outcomes.

Policy search scores a policy over T = 100 steps in which the model feeds back its own
predictions, so a model trained only one step ahead is asked something it never practised
(the windowed IB model predicts fatigue's change with an RMSE of 0.66 of its own std). A
rolling model is therefore trained on sequences: it reads ``history`` observed steps, then
runs ``steps`` steps on its own under the recorded actions, predicting f and c from its own
earlier predictions (v, g, h and p follow the exact equations), and the loss is on those
free-running predictions (:class:`~gprl.models.rolling.RollingWorldModel`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gprl.data import Transitions


def free_run_sequences(transitions: Transitions, *, history: int, steps: int, stride: int,
                       predicted: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every ``stride``-th sequence of ``history + steps`` rows that lies within one episode.

    Returns:
        ``windows`` ``(n, history, n_states)`` (index 0 the newest observation, all observed),
        ``actions`` ``(n, steps, n_actions)`` taken from the window's last row on, and
        ``targets`` ``(n, steps, len(predicted))``: the observed values of the predicted
        variables after each of those actions.

    Raises:
        ValueError: no episode is long enough for one sequence.
    """
    states, actions, next_states = transitions.states, transitions.actions, transitions.next_states
    episodes = transitions.episodes
    boundaries = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1], True])
    lags, ahead = np.arange(history), np.arange(steps)
    windows, sequence_actions, targets = [], [], []
    for first, stop in zip(boundaries[:-1], boundaries[1:]):
        ends = np.arange(first + history - 1, stop - steps + 1, stride)  # the window's newest row
        if not len(ends):
            continue
        windows.append(states[ends[:, None] - lags[None, :]])
        sequence_actions.append(actions[ends[:, None] + ahead[None, :]])
        targets.append(next_states[ends[:, None] + ahead[None, :]][:, :, predicted])
    if not windows:
        longest = int(np.max(np.diff(boundaries))) if len(boundaries) > 1 else 0
        raise ValueError(f"free-running training needs episodes of at least history + steps = {history + steps} "
                         f"transitions; the longest here has {longest}. Collect longer episodes or lower "
                         "free_run_steps.")
    return np.concatenate(windows), np.concatenate(sequence_actions), np.concatenate(targets)
