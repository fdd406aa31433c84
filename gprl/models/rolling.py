"""RollingWorldModel: the Industrial Benchmark's recurrent model, carrying its hidden state.

:class:`~gprl.models.recurrent.RecurrentWorldModel` re-reads the whole 30-step window
through its GRUs at every model step (30 recurrent steps per step). Siemens' recurrent
control networks instead unfold the past once to initialise and let the future run free:
this model warms its GRUs up once on a start state's observed window
(:meth:`rollout_states`) and then advances them by one recurrent step per model step, so a
step costs one GRU cell per predicted variable instead of thirty.

Model state. What a rollout carries per row is opaque to it: a flat vector made of the
observation window (lag-major, index 0 the newest observation, exactly the columns
:class:`~gprl.search.inputs.InputColumns` reads a policy's lagged inputs from) followed by
the hidden state of the f and the c net. Policy search builds these from its start windows
once (``rollout_states``) and hands them to ``step``; Markov models and the windowed model
have no such method and their states are what they always were.

The nets are the windowed model's (:class:`~gprl.models.recurrent.SequencePredictor`):
the hidden state after the newest observation of a window is the same in both models, so
their first step from a start window is identical, and later steps differ only in that the
rolling model remembers beyond 30 steps.
"""

from __future__ import annotations

from typing import Any

import torch

from gprl.envs.industrial_benchmark import ib_reward
from gprl.models.base import StepResult
from gprl.models.recurrent import PREDICTED, RecurrentWorldModel


class RollingWorldModel(RecurrentWorldModel):
    """GRU world model of the Industrial Benchmark whose hidden state rolls forward.

    Takes the arguments of :class:`~gprl.models.recurrent.RecurrentWorldModel`. Its states
    are ``(batch, history * 6 + 2 * hidden_size)`` (see the module docstring); build them
    from observation windows with :meth:`rollout_states`.
    """

    registry_name = "rolling"

    @property
    def state_width(self) -> int:
        """Numbers per row of the model state: the window, then the two hidden states."""
        return self.history * len(self.state_names) + len(PREDICTED) * self.hidden_size

    def rollout_states(self, windows: torch.Tensor) -> torch.Tensor:
        """Model states from observation windows ``(batch, H, 6)`` (index 0 newest): the
        window itself and each net's hidden state after reading it, oldest observation first."""
        self._check_fitted("rollout_states")
        windows = torch.as_tensor(windows, device=self.device).to(torch.float32)
        expected = (self.history, len(self.state_names))
        if windows.ndim != 3 or tuple(windows.shape[1:]) != expected:
            raise ValueError(f"windows must have shape (batch, {expected[0]}, {expected[1]}) (index 0 newest), "
                             f"got {tuple(windows.shape)}.")
        sequence = (windows.flip(1) - self._mean) / self._std
        hidden = []
        with torch.no_grad():
            for net, features in zip(self.nets_, self._features):
                _, last = net.gru(sequence.index_select(2, features))
                hidden.append(last[-1])
        return torch.cat([windows.reshape(len(windows), -1), *hidden], dim=1).contiguous()

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Advance model states ``(batch, state_width)`` under actions ``(batch, 3)``.

        v, g and h move by the action exactly, p is carried, f and c change by what each
        net's head predicts from its hidden state and the action; each GRU then reads the
        new observation. Rewards are −c − 3f of the new observation; the IB never ends.
        """
        self._check_fitted("step")
        states, actions = self._check_rolling_batch(states, actions)
        n_rows, width = len(states), self.history * len(self.state_names)
        next_states = torch.empty_like(states)
        with torch.no_grad():
            actions = torch.maximum(torch.minimum(actions, self._action_high), self._action_low)
            for start in range(0, n_rows, self.chunk_size):
                stop = min(start + self.chunk_size, n_rows)
                next_states[start:stop] = self._advance(states[start:stop], actions[start:stop], width)
            newest = next_states[:, : len(self.state_names)].index_select(1, self._canonical)
            rewards = ib_reward(newest)
        return StepResult(next_states, rewards, torch.zeros(n_rows, dtype=torch.bool, device=self.device))

    def _advance(self, states: torch.Tensor, actions: torch.Tensor, width: int) -> torch.Tensor:
        n_states = len(self.state_names)
        current = states[:, :n_states]
        hidden = states[:, width:].view(len(states), len(PREDICTED), self.hidden_size)
        new = self._apply_action(current, actions)
        context = torch.cat([actions, ((new - self._mean) / self._std).index_select(1, self._steerings)], dim=1)
        changes = torch.stack([net.head(torch.cat([hidden[:, index], context], dim=1)).squeeze(1)
                               for index, net in enumerate(self.nets_)], dim=1) * self._change_std
        new[:, self._predicted_index] = current.index_select(1, self._predicted_index) + changes
        normalised = (new - self._mean) / self._std
        next_hidden = [
            net.gru(normalised.index_select(1, features).unsqueeze(1), hidden[:, index].unsqueeze(0).contiguous())[1][-1]
            for index, (net, features) in enumerate(zip(self.nets_, self._features))
        ]
        return torch.cat([new, states[:, : width - n_states], *next_hidden], dim=1)

    def _check_rolling_batch(self, states: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        states = torch.as_tensor(states, device=self.device).to(torch.float32)
        actions = torch.as_tensor(actions, device=self.device).to(torch.float32)
        if states.ndim != 2 or states.shape[1] != self.state_width:
            raise ValueError(
                f"states must be rolling model states of shape (batch, {self.state_width}) (window, then hidden "
                f"states; build them with rollout_states(windows)), got {tuple(states.shape)}."
            )
        if actions.shape != (states.shape[0], len(self.action_names)):
            raise ValueError(
                f"actions must have shape ({states.shape[0]}, {len(self.action_names)}), got {tuple(actions.shape)}."
            )
        return states, actions

    def next_observations(self, windows: Any, actions: Any) -> torch.Tensor:
        """The predicted next observation ``(batch, 6)`` after each window and action (one step)."""
        return self.step(self.rollout_states(windows), actions).next_states[:, : len(self.state_names)]

    def __repr__(self) -> str:
        return f"RollingWorldModel(history={self.history}, hidden_size={self.hidden_size}, seed={self.seed})"
