"""Save and load an :class:`~gprl.models.mlp.MLPWorldModel` as tensors plus JSON.

The stacked nets are written layer by layer (``dynamics.weight.0``, ``outcome.bias.2``, ...)
next to the normalisation statistics, all as float tensors, so that a saved model loads
with ``torch.load(..., weights_only=True)`` (see :mod:`gprl.models.serialization`) and
never runs code. ``model.json`` keeps the constructor parameters, the data spaces and the
generalisation errors; the benchmark's reward function is looked up again on load rather
than stored.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd
import torch

from gprl.models.base import data_spaces, set_data_spaces
from gprl.models.fused import StackedMLPs
from gprl.models.serialization import read_model, save_model, saved_parameters
from gprl.models.training import ERROR_COLUMNS

if TYPE_CHECKING:
    from gprl.models.mlp import MLPWorldModel

DYNAMICS_STATISTICS = ("input_mean", "input_std", "delta_mean", "delta_std")
OUTCOME_STATISTICS = ("outcome_input_mean", "outcome_input_std", "outcome_mean", "outcome_std")


def save_mlp_model(model: MLPWorldModel, directory: str | Path) -> Path:
    """Write a fitted model's ``weights.pt`` (tensors only) and ``model.json`` into ``directory``."""
    tensors = stack_tensors("dynamics", model.dynamics_)
    statistics = {name: getattr(model, f"{name}_") for name in DYNAMICS_STATISTICS}
    if model.reward == "learned":
        tensors.update(stack_tensors("outcome", model.outcome_))
        statistics.update({name: getattr(model, f"{name}_") for name in OUTCOME_STATISTICS})
    tensors.update({name: torch.as_tensor(value, dtype=torch.float64) for name, value in statistics.items()})
    metadata = {
        "parameters": model.get_params(),
        **data_spaces(model),
        "generalisation_errors": model.generalisation_errors_,
    }
    return save_model(directory, model.registry_name, metadata, tensors)


def load_mlp_model(
    cls: type[MLPWorldModel], directory: str | Path, *, device: str | torch.device = "cpu"
) -> MLPWorldModel:
    """Rebuild a model written by :func:`save_mlp_model`; ``cls`` is the class to construct."""
    metadata, tensors = read_model(directory, cls.registry_name)
    parameters = {**saved_parameters(metadata, cls, directory), "device": device}
    parameters["hidden_sizes"] = tuple(parameters["hidden_sizes"])
    model = cls(**parameters)
    set_data_spaces(model, metadata)
    n_states, n_actions = len(model.state_names), len(model.action_names)
    model.dynamics_ = load_stack(
        "dynamics", tensors, n_states + n_actions, n_states, model.hidden_sizes, model.device
    )
    for name in DYNAMICS_STATISTICS:
        setattr(model, f"{name}_", tensors[name].numpy())
    model.physics_ = None
    if model.reward == "learned":
        model.outcome_ = load_stack("outcome", tensors, n_states, 2, model.hidden_sizes, model.device)
        for name in OUTCOME_STATISTICS:
            setattr(model, f"{name}_", tensors[name].numpy())
    else:
        from gprl.envs import make_physics

        model.physics_ = make_physics(model.benchmark, **model.env_kwargs)
    model.generalisation_errors_ = pd.DataFrame.from_records(
        metadata.get("generalisation_errors", []), columns=ERROR_COLUMNS
    )
    model._build_kernels()
    return model


def stack_tensors(prefix: str, stack: StackedMLPs) -> dict[str, torch.Tensor]:
    """The layers of ``stack`` as ``{prefix}.weight.{i}`` / ``{prefix}.bias.{i}`` tensors."""
    tensors = {}
    for index, (weight, bias) in enumerate(zip(stack.weights, stack.biases)):
        tensors[f"{prefix}.weight.{index}"] = weight.detach()
        tensors[f"{prefix}.bias.{index}"] = bias.detach()
    return tensors


def load_stack(
    prefix: str,
    tensors: dict[str, torch.Tensor],
    n_inputs: int,
    n_nets: int,
    hidden_sizes: Sequence[int],
    device: torch.device,
) -> StackedMLPs:
    """A :class:`StackedMLPs` with the layers :func:`stack_tensors` wrote under ``prefix``.

    Raises:
        ValueError: a saved layer's shape does not match ``hidden_sizes``.
    """
    # The shapes first: model.json's hidden_sizes may ask for more than weights.pt holds (a
    # 10^9-unit layer), and nothing is allocated until the stored tensors say the same.
    widths = [n_inputs, *hidden_sizes, 1]
    for index, (fan_in, fan_out) in enumerate(zip(widths[:-1], widths[1:])):
        stored = tensors.get(f"{prefix}.weight.{index}")
        expected = (n_nets, fan_out, fan_in)
        if stored is None or tuple(stored.shape) != expected:
            found = "no such tensor" if stored is None else f"shape {tuple(stored.shape)}"
            raise ValueError(f"saved {prefix} layer {index} has {found}, expected {expected} from the saved "
                             f"hidden_sizes {tuple(hidden_sizes)[:8]}; the model files do not belong together.")
    if f"{prefix}.weight.{len(widths) - 1}" in tensors:
        raise ValueError(f"weights.pt holds more {prefix} layers than the saved hidden_sizes "
                         f"{tuple(hidden_sizes)[:8]}; the model files do not belong together.")
    stack = StackedMLPs(n_inputs, n_nets, hidden_sizes, device=device)
    with torch.no_grad():
        for index, (weight, bias) in enumerate(zip(stack.weights, stack.biases)):
            weight.copy_(tensors[f"{prefix}.weight.{index}"])
            bias.copy_(tensors[f"{prefix}.bias.{index}"])
    return stack
