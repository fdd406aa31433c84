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

Where the time goes. A step's arithmetic is small, 6,186 FLOPs per row with the default
sizes (:attr:`~RollingWorldModel.flops_per_row`: two one-step GRU cells and two ReLU heads),
but each row's state is 848 bytes, 85 % of it the window, which is only shifted. Through
torch the step is some forty small operations per chunk, each writing a chunk-sized
intermediate, then the copy of the window, then a fresh result tensor whose pages the CPU
faults in on first touch: 0.91 s per 10^6 rows on the 2-core development machine, of which
0.36 s is filling the fresh tensor alone. On the CPU the default ``kernel_backend="auto"``
runs the compiled step of :mod:`gprl.models.rolling_kernel` instead: one pass per block of
rows, each state row read and each result row written once, the result on huge pages;
0.22 s per 10^6 rows (x4.1; ``benchmarks/rolling_model_speed.py``, best of alternating
rounds, 2 threads).

Policy search moves even less. A step reads only the newest observation and shifts the
rest, so the model says ``shifts_window`` and offers :meth:`~RollingWorldModel.step_newest`
on short rows ``[newest observation, hidden states]`` (38 numbers instead of 212): the
segment rollout keeps the window itself, as a ring of the observations it produced
(:mod:`gprl.search.window_ring`), and the model writes into the rollout's spare buffer. A
late IB paper generation (1.06 * 10^8 rows) took 55.8 s on full rows and 21.0 s this way,
the same fitness bit for bit; the step itself 0.126 s per 10^6 short rows.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd
import torch

from gprl.envs.industrial_benchmark import ib_reward
from gprl.models.base import StepResult
from gprl.models.free_run import free_run_sequences
from gprl.models.fused import BACKENDS, _resolve_backend
from gprl.models.recurrent import HISTORY_FEATURES, PREDICTED, RecurrentWorldModel, mean_over_parts
from gprl.models.training import train_with_early_stopping

if TYPE_CHECKING:
    from gprl.data import Transitions

TRAINING_CHOICES = ("free_run", "one_step")


class RollingWorldModel(RecurrentWorldModel):
    """GRU world model of the Industrial Benchmark whose hidden state rolls forward.

    Takes the arguments of :class:`~gprl.models.recurrent.RecurrentWorldModel`, and:

    Args:
        training: ``"free_run"`` (default): trained for rollouts, see :mod:`gprl.models.free_run`;
            ``"one_step"``: the windowed model's one-step training.
        free_run_steps: free-running steps after the warm-up window in each training sequence.
        sequence_stride: rows between the starts of consecutive training sequences.
        kernel_backend: ``"auto"`` (the compiled numba step of :mod:`gprl.models.rolling_kernel`
            on the CPU when numba is installed, else torch), ``"compiled"`` or ``"torch"``. The
            two agree to float32 rounding; v, g, h and the rewards bit for bit.

    Attributes (after ``fit`` or ``load``), besides the windowed model's:
        kernel_backend_: the step in use, ``"compiled"`` or ``"torch"``.

    Its states are ``(batch, history * 6 + 2 * hidden_size)`` (see the module docstring);
    build them from observation windows with :meth:`rollout_states`.
    """

    registry_name = "rolling"
    step_returns_new_states = True  # both backends allocate each step's result (WorldModel's docs)
    shifts_window = True  # a step reads the newest observation only: rollouts may keep the window (step_newest)

    # The parent's parameters are spelled out, not passed as **options: a saved model's
    # parameters are checked against this signature before the constructor sees them.
    def __init__(
        self,
        *,
        history: int = 30,
        hidden_size: int = 16,
        head_size: int = 16,
        max_epochs: int = 100,
        batch_size: int = 256,
        learning_rate: float = 3e-3,
        patience: int = 10,
        seed: int | None = 0,
        device: str | torch.device = "cpu",
        chunk_size: int = 16_384,
        progress: bool | None = None,
        training: str = "free_run",
        free_run_steps: int = 50,
        sequence_stride: int = 5,
        kernel_backend: str = "auto",
    ) -> None:
        super().__init__(history=history, hidden_size=hidden_size, head_size=head_size, max_epochs=max_epochs,
                         batch_size=batch_size, learning_rate=learning_rate, patience=patience, seed=seed,
                         device=device, chunk_size=chunk_size, progress=progress)
        self.training = training
        self.free_run_steps = free_run_steps
        self.sequence_stride = sequence_stride
        self.kernel_backend = kernel_backend

    def _check_parameters(self) -> None:
        super()._check_parameters()
        if self.kernel_backend not in BACKENDS:
            raise ValueError(f"kernel_backend must be one of {list(BACKENDS)}, got {self.kernel_backend!r}.")
        _resolve_backend(self.kernel_backend, self.device)  # compiled on a GPU, or without numba: say so now
        if self.training not in TRAINING_CHOICES:
            raise ValueError(f"training must be one of {', '.join(map(repr, TRAINING_CHOICES))}, got {self.training!r}.")
        for name in ("free_run_steps", "sequence_stride"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}.")

    def fit(
        self,
        transitions: Transitions,
        validation: Transitions | None = None,
        generalisation: Transitions | None = None,
    ) -> RollingWorldModel:
        """Train as :meth:`RecurrentWorldModel.fit <gprl.models.recurrent.RecurrentWorldModel.fit>`
        does, then build the step kernel on the final weights."""
        self._compiled_step = None  # the nets change while training: torch steps until they are final
        super().fit(transitions, validation, generalisation)
        self._build_kernel()
        return self

    def _build_kernel(self) -> None:
        self.kernel_backend_ = _resolve_backend(self.kernel_backend, self.device)
        self._compiled_step = None
        if self.kernel_backend_ == "compiled":
            from gprl.models.rolling_kernel import CompiledRollingStep  # imports numba

            self._compiled_step = CompiledRollingStep(self)

    def with_kernel_backend(self, backend: str) -> RollingWorldModel:
        """A copy that shares the trained nets but steps with another kernel backend.

        For benchmarks and for checking one backend against the other on the same model.
        """
        self._check_fitted("with_kernel_backend")
        twin = copy.copy(self)
        twin.kernel_backend = backend
        twin._check_parameters()
        twin._build_kernel()
        return twin

    @classmethod
    def load(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> RollingWorldModel:
        """Rebuild a model written by :meth:`save`, with the kernel backend it was saved with."""
        model = super().load(directory, device=device)
        model._build_kernel()
        return model

    def _train(self, train: Transitions, validation: Transitions, generator: torch.Generator) -> pd.DataFrame:
        """``"free_run"``: warm up on ``history`` observed steps, then ``free_run_steps`` steps
        on the model's own f and c under the recorded actions, with the loss on those
        (squared error in units of each variable's std); ``"one_step"``: the windowed model's."""
        if self.training == "one_step":
            return super()._train(train, validation, generator)
        options = {"history": self.history, "steps": self.free_run_steps, "stride": self.sequence_stride,
                   "predicted": self._predicted}
        as_tensors = lambda arrays: tuple(torch.as_tensor(a, dtype=torch.float32, device=self.device) for a in arrays)
        train_inputs = as_tensors(free_run_sequences(train, **options))
        validation_inputs = as_tensors(free_run_sequences(validation, **options))
        scale = torch.as_tensor(self.observation_std_[self._predicted], dtype=torch.float32, device=self.device)

        def losses(tensors: tuple[torch.Tensor, ...]) -> torch.Tensor:
            windows, actions, targets = tensors
            hidden, current = self._warm_up(windows), windows[:, 0]
            total = torch.zeros(len(PREDICTED), device=self.device)
            for step in range(actions.shape[1]):
                current, hidden = self._transition(current, hidden, actions[:, step])
                error = (current.index_select(1, self._predicted_index) - targets[:, step]) / scale
                total = total + error.square().mean(0)
            return total / actions.shape[1]

        return train_with_early_stopping(
            list(self.nets_.parameters()),
            [list(net.parameters()) for net in self.nets_],
            lambda indices: losses(tuple(tensor[indices] for tensor in train_inputs)),
            lambda: mean_over_parts(losses, validation_inputs, size=2048),
            len(train_inputs[0]),
            self._training_settings("rolling"),
            generator=generator,
            group_names=list(PREDICTED),
        )

    def get_params(self) -> dict[str, Any]:
        return {**super().get_params(), "training": self.training, "free_run_steps": self.free_run_steps,
                "sequence_stride": self.sequence_stride, "kernel_backend": self.kernel_backend}

    @property
    def flops_per_row(self) -> int:
        """Floating-point operations of one row's step, counted from the layer sizes.

        Two per weight (a multiply and an add), one per bias and one per element-wise
        operation, a sigmoid or tanh counting as one; the window shift is a copy and counts
        nothing. With the default sizes 6,186, of which 5,600 are the weights'.
        """
        hidden, head = self.hidden_size, self.head_size
        n_context = 6  # the 3 actions and the 3 steerings after them
        flops = 0
        for name in PREDICTED:
            n_inputs = len(HISTORY_FEATURES[name])
            flops += 2 * 3 * hidden * (n_inputs + hidden) + 2 * 3 * hidden  # gate weights; bias_ih, bias_hh
            flops += 3 * hidden + 6 * hidden  # sigmoid, sigmoid, tanh; r * (.) + (.), (1 - z) * n + z * h
            flops += 2 * head * (hidden + n_context) + head + head  # first layer with bias, ReLU
            flops += 2 * head + 1  # output layer with bias
        # action clip (3 x 2) and move (3 x 3), context normalisation (3 x 2), change scaling and add (2 x 2),
        # the GRU inputs' normalisation (6 x 2), the reward (3)
        return flops + 6 + 9 + 6 + 4 + 12 + 3

    @property
    def state_width(self) -> int:
        """Numbers per row of the model state: the window, then the two hidden states."""
        return self.history * len(self.state_names) + len(PREDICTED) * self.hidden_size

    @property
    def rows_independent(self) -> bool:
        """Whether a row's step result is the same whatever other rows share the batch: true of
        the compiled kernel (each row computed alone, in a fixed order); torch's batched
        matrix products may round a row differently in batches of other sizes."""
        return getattr(self, "kernel_backend_", None) == "compiled"

    @property
    def newest_width(self) -> int:
        """Numbers per row that :meth:`step_newest` takes: the newest observation, the hidden states."""
        return len(self.state_names) + len(PREDICTED) * self.hidden_size

    def rollout_states(self, windows: torch.Tensor) -> torch.Tensor:
        """Model states from observation windows ``(batch, H, 6)`` (index 0 newest): the
        window itself and each net's hidden state after reading it, oldest observation first."""
        self._check_fitted("rollout_states")
        windows = torch.as_tensor(windows, device=self.device).to(torch.float32)
        expected = (self.history, len(self.state_names))
        if windows.ndim != 3 or tuple(windows.shape[1:]) != expected:
            raise ValueError(f"windows must have shape (batch, {expected[0]}, {expected[1]}) (index 0 newest), "
                             f"got {tuple(windows.shape)}.")
        with torch.no_grad():
            hidden = self._warm_up(windows)
        return torch.cat([windows.reshape(len(windows), -1), *hidden], dim=1).contiguous()

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Advance model states ``(batch, state_width)`` under actions ``(batch, 3)``.

        v, g and h move by the action exactly, p is carried, f and c change by what each
        net's head predicts from its hidden state and the action; each GRU then reads the
        new observation. Rewards are −c − 3f of the new observation; the IB never ends.
        Runs the compiled kernel when ``kernel_backend_`` is ``"compiled"``, else torch in
        chunks of ``chunk_size`` rows.
        """
        self._check_fitted("step")
        states, actions = self._check_rolling_batch(states, actions, self.state_width)
        return self._step_rows(states, actions, self.history)

    def step_newest(self, states: torch.Tensor, actions: torch.Tensor, *,
                    out: torch.Tensor | None = None) -> StepResult:
        """:meth:`step` on rows ``[newest observation, hidden states]`` (``newest_width`` numbers).

        A step reads only the newest observation of the window and shifts the older lags,
        so a rollout that keeps the window itself (``shifts_window``, WorldModel's docs)
        steps these short rows: the numbers ``step`` gives for them, bit for bit, without
        moving 180 window numbers per row. ``out`` (a contiguous float32 tensor of the
        states' shape, not overlapping them) receives the next rows: a rollout that
        alternates two buffers allocates nothing per step.
        """
        self._check_fitted("step_newest")
        states, actions = self._check_rolling_batch(states, actions, self.newest_width)
        return self._step_rows(states, actions, 1, out)

    def _step_rows(self, states: torch.Tensor, actions: torch.Tensor, history: int,
                   out: torch.Tensor | None = None) -> StepResult:
        """Step rows whose window holds ``history`` observations, the hidden states after it."""
        n_rows = len(states)
        terminals = torch.zeros(n_rows, dtype=torch.bool, device=self.device)
        compiled = getattr(self, "_compiled_step", None)
        if compiled is not None:  # clips the actions itself
            next_states, rewards = compiled(states.detach().contiguous(), actions.detach().contiguous(),
                                            history=history, out=out)
            return StepResult(next_states, rewards, terminals)
        width = history * len(self.state_names)
        next_states = torch.empty_like(states) if out is None else out
        with torch.no_grad():
            actions = torch.maximum(torch.minimum(actions, self._action_high), self._action_low)
            for start in range(0, n_rows, self.chunk_size):
                stop = min(start + self.chunk_size, n_rows)
                next_states[start:stop] = self._advance(states[start:stop], actions[start:stop], width)
            newest = next_states[:, : len(self.state_names)].index_select(1, self._canonical)
            rewards = ib_reward(newest)
        return StepResult(next_states, rewards, terminals)

    def _advance(self, states: torch.Tensor, actions: torch.Tensor, width: int) -> torch.Tensor:
        n_states = len(self.state_names)
        hidden = states[:, width:].view(len(states), len(PREDICTED), self.hidden_size)
        new, next_hidden = self._transition(states[:, :n_states], list(hidden.unbind(1)), actions)
        return torch.cat([new, states[:, : width - n_states], *next_hidden], dim=1)

    def _transition(self, current: torch.Tensor, hidden: list[torch.Tensor],
                    actions: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The next observation and hidden states from the newest observation and the hidden states.

        Differentiable: free-running training unrolls it (no in-place writes on its inputs).
        """
        after_action = self._apply_action(current, actions)
        context = torch.cat([actions, ((after_action - self._mean) / self._std).index_select(1, self._steerings)], dim=1)
        changes = torch.stack([net.head(torch.cat([state, context], dim=1)).squeeze(1)
                               for state, net in zip(hidden, self.nets_)], dim=1) * self._change_std
        predicted = current.index_select(1, self._predicted_index) + changes
        new = after_action.index_copy(1, self._predicted_index, predicted)
        normalised = (new - self._mean) / self._std
        next_hidden = [
            net.gru(normalised.index_select(1, features).unsqueeze(1), state.unsqueeze(0).contiguous())[1][-1]
            for state, net, features in zip(hidden, self.nets_, self._features)
        ]
        return new, next_hidden

    def _warm_up(self, windows: torch.Tensor) -> list[torch.Tensor]:
        """Each net's hidden state after reading ``windows`` (index 0 newest) from the oldest on."""
        sequence = (windows.flip(1) - self._mean) / self._std
        return [net.gru(sequence.index_select(2, features))[1][-1] for net, features in zip(self.nets_, self._features)]

    def _check_rolling_batch(self, states: torch.Tensor, actions: torch.Tensor,
                             width: int) -> tuple[torch.Tensor, torch.Tensor]:
        states = torch.as_tensor(states, device=self.device).to(torch.float32)
        actions = torch.as_tensor(actions, device=self.device).to(torch.float32)
        if states.ndim != 2 or states.shape[1] != width:
            what = "window" if width == self.state_width else "newest observation"
            raise ValueError(
                f"states must be rolling model states of shape (batch, {width}) ({what}, then hidden "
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
