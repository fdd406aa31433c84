"""D̂: the NN policy's own states and actions on the world model, for symbolic regression.

"D̂ contains tuples (s, â), where â are the generated actions of policy π̂ on state s. The
states originate from trajectories created by policy π̂ on world model g̃" (Hein, Udluft &
Runkler 2018, §4); 70,000 samples for MC and CPB, 100,000 for the IB (Table 2). Here the
trajectories start from states drawn by the search's start-state protocol and run for the
benchmark's horizon; states the model calls absorbing are not recorded (no policy acts
there). Rounds of fresh start states are rolled out until enough states are collected --
CPB's data protocol, where most start states have already failed, needs several -- and
``n_samples`` of them are drawn without replacement.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import torch

from gprl.data.start_states import sample_start_states
from gprl.search.fitness import task_layer

logger = logging.getLogger(__name__)

__all__ = ["imitation_data"]

MAX_ROUNDS = 100


def imitation_data(model: Any, policy: Any, *, n_samples: int, horizon: int, protocol: str, physics: Any,
                   transitions: Any, round_size: int = 1000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(observations, actions)``: ``n_samples`` states the policy visits on ``model`` and its actions.

    Observations are states ``(n, d)`` or windows ``(n, H, d)`` (history models), as the
    policy and an equation read them; actions are the policy's, clipped to the bounds.
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
        raise ValueError(f"n_samples must be a positive int, got {n_samples!r}.")
    rng = np.random.default_rng(seed)
    history = int(getattr(model, "history", 0) or 0)
    observations, actions, collected = [], [], 0
    for _ in range(MAX_ROUNDS):
        starts = sample_start_states(protocol, n=round_size, rng=rng, physics=physics, transitions=transitions,
                                     history=history)
        for states, chosen in _trajectories(model, policy, starts, horizon, history):
            observations.append(states)
            actions.append(chosen)
            collected += len(states)
        if collected >= n_samples:
            break
    else:
        raise ValueError(f"the policy visited only {collected} live states in {MAX_ROUNDS} rounds of {round_size} "
                         f"start states; ask for fewer than {n_samples} samples.")
    observations, actions = np.concatenate(observations), np.concatenate(actions)
    rows = rng.choice(len(observations), size=n_samples, replace=False)
    logger.info("D̂: %d of %d visited states", n_samples, len(observations))
    return observations[rows], actions[rows]


def _trajectories(model: Any, policy: Any, starts: np.ndarray, horizon: int, history: int):
    """Per step, the live observations and the policy's actions there (then the model steps)."""
    observation_width = history * len(model.state_names) if history else None
    states = torch.as_tensor(starts, dtype=torch.float32, device=getattr(model, "device", "cpu"))
    rollout_states = getattr(model, "rollout_states", None)
    if rollout_states is not None:
        states = rollout_states(states)
    live = np.ones(len(starts), dtype=bool)
    task = task_layer(model)
    if history == 0 and task is not None:
        live &= ~np.asarray(task.terminal(starts), dtype=bool).reshape(-1)
    with torch.no_grad():
        for _ in range(horizon):
            if not live.any():
                return
            observed = _observations(states, history, observation_width, len(model.state_names))
            chosen = np.asarray(policy(observed), dtype=np.float64).reshape(len(observed), -1)
            yield observed[live], chosen[live]
            result = model.step(states, torch.as_tensor(chosen, dtype=torch.float32, device=states.device))
            states = result.next_states
            live &= ~result.terminals.reshape(-1).cpu().numpy().astype(bool)


def _observations(states: torch.Tensor, history: int, width: int | None, n_states: int) -> np.ndarray:
    """What the policy reads of model states: the states, or the observation windows."""
    values = states.double().cpu().numpy()
    if not history:
        return values
    flat = values.reshape(len(values), -1)[:, :width]  # a rolling model's hidden state follows the window
    return flat.reshape(len(values), history, n_states)
