"""The interface every world model implements, built-in or from a plugin."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, runtime_checkable

import torch

if TYPE_CHECKING:
    from gprl.data import Transitions


class StepResult(NamedTuple):
    """One batched model step: successor states, rewards ``(batch,)``, terminal flags ``(batch,)``."""

    next_states: torch.Tensor
    rewards: torch.Tensor
    terminals: torch.Tensor


@runtime_checkable
class WorldModel(Protocol):
    """A learned (or exact) simulator that policy search rolls out in batches.

    Markov models (``history == 0``) take states of shape ``(batch, n_states)``.
    History models (``history == H``) take observation windows of shape
    ``(batch, H, n_states)`` with index 0 the newest observation (lag 0), and
    return the window shifted by one step with the new observation at index 0.

    A model that carries more than the window (a recurrent hidden state) may define
    ``rollout_states(windows) -> states``: policy search then builds its rollout states
    from the start windows once and passes only those to ``step``. Such a state is a flat
    ``(batch, k)`` row whose first ``H * n_states`` numbers are the window, lag-major (where
    a policy's lagged inputs are read); the rest is the model's own
    (:class:`~gprl.models.rolling.RollingWorldModel`).

    A model whose ``step`` returns newly allocated next states every call (never a buffer it
    writes again) may say so with ``step_returns_new_states = True``: rollouts then keep
    them as the next step's input without a copy.

    A model with such states whose ``step`` reads only the newest observation of the window
    and shifts the rest by one lag may say so with ``shifts_window = True`` and define
    ``step_newest(rows, actions) -> StepResult`` on rows ``[newest observation, the model's
    own numbers]`` (``newest_width`` of them), returning the same numbers ``step`` gives for
    those columns. Rollouts then keep the window themselves, writing one observation per
    row and step instead of moving the whole window through the model. With
    ``rows_independent = True`` as well (a row's result does not depend on which other rows
    share the batch) they step only one row per group of rows in the same state under the
    same action (:mod:`gprl.search.twin_rows`).

    An ensemble may expose ``members``, a sequence of world models of the same spaces: the
    search then scores each front entry on every member as well (``member_returns``,
    :mod:`gprl.search.member_returns`; ``gprl_plugins.ensemble`` is one).
    """

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    history: int
    device: torch.device

    def fit(self, transitions: Transitions) -> WorldModel:
        """Train on batch data; returns ``self``."""

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Advance a batch of any size by one step under ``actions`` ``(batch, n_actions)``."""

    def save(self, directory: str | Path) -> Path:
        """Write weights (``torch.save`` of tensors only) and JSON metadata into ``directory``."""

    @classmethod
    def load(cls, directory: str | Path) -> WorldModel:
        """Rebuild a saved model without unpickling arbitrary objects."""


REQUIRED_ATTRIBUTES = ("fit", "step", "save", "load")


def check_world_model_class(candidate: object) -> str | None:
    """Return why ``candidate`` is not a world-model class, or ``None`` when it is."""
    if not isinstance(candidate, type):
        return f"expected a class, got {type(candidate).__name__}"
    missing = [name for name in REQUIRED_ATTRIBUTES if not callable(getattr(candidate, name, None))]
    if missing:
        return f"class {candidate.__name__} lacks {', '.join(missing)}"
    return None


DATA_SPACE_FIELDS = ("state_names", "action_names", "action_low", "action_high", "benchmark", "env_kwargs")


def data_spaces(source: Transitions | Mapping[str, Any]) -> dict[str, Any]:
    """What a world model keeps of its data besides weights: names, action bounds, benchmark.

    ``source`` is the training data or a saved model's metadata; the result holds tuples,
    floats and a dict, ready both to set on a model and to write as JSON.
    """
    get = source.get if isinstance(source, Mapping) else lambda name: getattr(source, name)
    return {
        "state_names": tuple(get("state_names")),
        "action_names": tuple(get("action_names")),
        "action_low": tuple(float(value) for value in get("action_low")),
        "action_high": tuple(float(value) for value in get("action_high")),
        "benchmark": get("benchmark"),
        "env_kwargs": dict(get("env_kwargs") or {}),
    }


def set_data_spaces(model: Any, source: Transitions | Mapping[str, Any]) -> None:
    """Set :func:`data_spaces` of ``source`` as attributes of ``model`` (in fit and load)."""
    for name, value in data_spaces(source).items():
        setattr(model, name, value)


def checked_batch(
    model: Any, states: Any, actions: Any, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """``states`` ``(batch, n_states)`` and ``actions`` ``(batch, n_actions)`` as ``dtype`` tensors
    on the model's device, or a ``ValueError`` naming the shape a Markov model's step needs."""
    states = torch.as_tensor(states, device=model.device)
    actions = torch.as_tensor(actions, device=model.device)
    n_states, n_actions = len(model.state_names), len(model.action_names)
    if states.ndim != 2 or states.shape[1] != n_states:
        raise ValueError(
            f"states must have shape (batch, {n_states}) for {model.state_names}, got {tuple(states.shape)}."
        )
    if actions.shape != (states.shape[0], n_actions):
        raise ValueError(
            f"actions must have shape ({states.shape[0]}, {n_actions}) to match the states, "
            f"got {tuple(actions.shape)}."
        )
    return states.to(dtype), actions.to(dtype)
