"""EnsembleWorldModel: K bootstrapped MLP world models, for fitness under model uncertainty.

The paper explains its results by model error: a neural-network policy finds and exploits
the places where the world model is wrong, a short equation can do so less. One model
cannot show this; several models trained on resamples of the same data can, because they
agree where the data pin the dynamics down and disagree where they do not (the bootstrap
view of model uncertainty). This plugin trains ``n_members`` :class:`gprl.MLPWorldModel`
members, each on a bootstrap resample of the training episodes (drawn with replacement;
the validation and generalisation episodes are held out once, for all members, so early
stopping never sees a training episode), and steps them all.

What the search optimises is the ``fitness`` setting:

* ``"mean"`` (default): the successor state is the members' mean prediction; reward and
  terminal flag come from the benchmark's reward function on it (as ``reward="known"``);
* ``"pessimistic"``: per row and step, the member predicting the lowest reward (the first
  such member on ties) supplies successor, reward and terminal flag -- the search then
  optimises a lower bound that no single member's error can lift. This per-step reading
  (rather than scoring on one fixed worst member) is ours; the issue leaves it open.

``members`` exposes the fitted members: after a search gprl scores every front entry on
each of them and saves those returns as the entry's ``member_returns`` (front.json), so the
spread across members sits next to every equation. Registered in ``setup.cfg`` as::

    [options.entry_points]
    gprl.world_models =
        ensemble = gprl_plugins.ensemble:EnsembleWorldModel
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import torch

from gprl import MLPWorldModel, NotFittedError
from gprl.models import StepResult, checked_batch, data_spaces, read_model, save_model, saved_parameters, set_data_spaces

if TYPE_CHECKING:
    from gprl import Transitions

FITNESS_CHOICES = ("mean", "pessimistic")
MAX_MEMBERS = 64  # a saved ensemble may not ask for more (each member is a directory to load)


class EnsembleWorldModel:
    """``n_members`` bootstrapped :class:`~gprl.MLPWorldModel` members (see the module docstring).

    Args:
        n_members: models in the ensemble (2 to 64).
        fitness: ``"mean"`` or ``"pessimistic"``: what ``step`` returns.
        hidden_sizes, max_epochs, batch_size, learning_rate, patience: of every member.
        seed: seeds the held-out split, the resamples and member ``k``'s training (``seed + k``).
        device, progress: as for :class:`~gprl.MLPWorldModel`.
    """

    history = 0
    registry_name = "ensemble"

    def __init__(self, *, n_members: int = 5, fitness: str = "mean", hidden_sizes: Sequence[int] = (10, 10, 10),
                 max_epochs: int = 200, batch_size: int = 256, learning_rate: float = 1e-3, patience: int = 20,
                 seed: int = 0, device: str | torch.device = "cpu", progress: bool | None = None) -> None:
        self.n_members = n_members
        self.fitness = fitness
        self.hidden_sizes = tuple(hidden_sizes)
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.patience = patience
        self.seed = seed
        self.device = torch.device(device)
        self.progress = progress

    def _check_settings(self) -> None:
        if isinstance(self.n_members, bool) or not isinstance(self.n_members, int) or \
                not 2 <= self.n_members <= MAX_MEMBERS:
            raise ValueError(f"n_members must be an int from 2 to {MAX_MEMBERS}, got {self.n_members!r}.")
        if self.fitness not in FITNESS_CHOICES:
            raise ValueError(f"fitness must be one of {', '.join(FITNESS_CHOICES)}, got {self.fitness!r}.")

    def _member(self, index: int) -> MLPWorldModel:
        return MLPWorldModel(hidden_sizes=self.hidden_sizes, max_epochs=self.max_epochs, batch_size=self.batch_size,
                             learning_rate=self.learning_rate, patience=self.patience, seed=self.seed + index,
                             device=self.device, progress=self.progress)

    # ------------------------------------------------------------------ training
    def fit(self, transitions: Transitions) -> EnsembleWorldModel:
        """Hold out 10 % + 10 % of the episodes, then fit each member on a bootstrap resample of the rest."""
        self._check_settings()
        if transitions.benchmark is None:
            raise ValueError("EnsembleWorldModel needs data from a gprl benchmark (its members use the known reward).")
        train, validation, generalisation = transitions.split((0.8, 0.1, 0.1), seed=self.seed)
        rng = np.random.default_rng(self.seed)
        members, errors = [], []
        for index in range(self.n_members):
            resample = bootstrap_episodes(train, rng)
            member = self._member(index).fit(resample, validation=validation, generalisation=generalisation)
            members.append(member)
            errors.append(member.generalisation_errors_.assign(member=index))
        self._set_members(members)
        self.generalisation_errors_ = pd.concat(errors, ignore_index=True)
        return self

    def _set_members(self, members: list[MLPWorldModel]) -> None:
        self.members_ = members
        set_data_spaces(self, data_spaces(members[0]))
        self.physics_ = members[0].physics_  # the task layer is the benchmark's, shared by all members

    @property
    def members(self) -> list[MLPWorldModel]:
        """The fitted members, in order (each a complete world model)."""
        if not hasattr(self, "members_"):
            raise NotFittedError("this EnsembleWorldModel is not fitted yet; call fit(transitions) first.")
        return list(self.members_)

    # ------------------------------------------------------------------ stepping
    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        """Every member's step, combined as ``fitness`` says; float32 states and rewards, bool terminals."""
        members = self.members
        states, actions = checked_batch(self, states, actions, torch.float32)
        results = [member.step(states, actions) for member in members]
        if self.fitness == "mean":
            next_states = torch.stack([result.next_states for result in results]).mean(0)
            rewards = torch.as_tensor(self.physics_.reward(next_states)).to(torch.float32)
            terminals = torch.as_tensor(self.physics_.terminal(next_states)).to(torch.bool)
            return StepResult(next_states, rewards, terminals)
        rewards = torch.stack([result.rewards.reshape(-1) for result in results])  # (members, rows)
        worst = torch.argmin(rewards, dim=0)  # the first of equal minima
        rows = torch.arange(len(worst), device=worst.device)
        next_states = torch.stack([result.next_states for result in results])[worst, rows]
        terminals = torch.stack([result.terminals.reshape(-1) for result in results])[worst, rows]
        return StepResult(next_states, rewards[worst, rows], terminals)

    @property
    def flops_per_row(self) -> int:
        return sum(member.flops_per_row for member in self.members)

    # ------------------------------------------------------------------ files
    def save(self, directory: str | Path) -> Path:
        """``model.json`` (parameters, data spaces) plus one MLP model directory per member."""
        directory = Path(directory)
        for index, member in enumerate(self.members):
            member.save(directory / f"member-{index}")
        metadata = {"parameters": self.get_params(), **data_spaces(self),
                    "generalisation_errors": self.generalisation_errors_}
        return save_model(directory, self.registry_name, metadata, {})

    @classmethod
    def load(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> EnsembleWorldModel:
        metadata, _ = read_model(directory, cls.registry_name)
        parameters = {**saved_parameters(metadata, cls, directory), "device": device}
        model = cls(**parameters)
        model._check_settings()  # bounds n_members before a member directory is opened
        members = [MLPWorldModel.load(Path(directory) / f"member-{index}", device=device)
                   for index in range(model.n_members)]
        if any(data_spaces(member) != data_spaces(members[0]) for member in members):
            raise ValueError(f"{directory}: the members were trained on different state or action spaces.")
        model._set_members(members)
        model.generalisation_errors_ = pd.DataFrame.from_records(metadata.get("generalisation_errors", []))
        return model

    def get_params(self) -> dict[str, Any]:
        return {"n_members": self.n_members, "fitness": self.fitness, "hidden_sizes": list(self.hidden_sizes),
                "max_epochs": self.max_epochs, "batch_size": self.batch_size, "learning_rate": self.learning_rate,
                "patience": self.patience, "seed": self.seed}

    def __repr__(self) -> str:
        return f"EnsembleWorldModel(n_members={self.n_members}, fitness={self.fitness!r}, seed={self.seed})"


def bootstrap_episodes(transitions: Transitions, rng: np.random.Generator) -> Transitions:
    """As many episodes as ``transitions`` has, drawn with replacement (each copy renumbered)."""
    frame, episode = transitions.frame, "episode"  # the schema's column (docs/data-protocols.md)
    groups = dict(tuple(frame.groupby(episode, sort=True)))
    drawn = rng.choice(np.array(sorted(groups)), size=len(groups), replace=True)
    parts = [groups[key].assign(**{episode: number}) for number, key in enumerate(drawn)]
    return dataclasses.replace(transitions, frame=pd.concat(parts, ignore_index=True))
