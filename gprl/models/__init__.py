"""World models: learned or exact simulators that policy search rolls out in batches.

Every model implements :class:`~gprl.models.base.WorldModel` (``fit``, batched ``step``,
weights-only ``save``/``load``). Built-in and plugin models are found by name through the
``gprl.world_models`` entry-point group:

>>> model = make("mlp", hidden_sizes=(10, 10, 10), seed=0)      # doctest: +SKIP
>>> model = load_model("runs/cart-pole/model")                   # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gprl import plugins
from gprl.models.base import (
    StepResult,
    WorldModel,
    check_world_model_class,
    checked_batch,
    data_spaces,
    set_data_spaces,
)
from gprl.models.mlp import MLPWorldModel, absorbed_rows
from gprl.models.recurrent import RecurrentWorldModel
from gprl.models.serialization import read_metadata, read_model, save_model, saved_parameters
from gprl.models.training import ERROR_COLUMNS, prediction_error_record
from gprl.models.true_dynamics import TrueDynamicsModel, open_loop_errors, summarise_open_loop_errors

GROUP = "gprl.world_models"

__all__ = [
    "ERROR_COLUMNS",
    "MLPWorldModel",
    "RecurrentWorldModel",
    "StepResult",
    "TrueDynamicsModel",
    "WorldModel",
    "absorbed_rows",
    "available",
    "checked_batch",
    "data_spaces",
    "load_model",
    "make",
    "model_class",
    "open_loop_errors",
    "prediction_error_record",
    "read_model",
    "save_model",
    "saved_parameters",
    "set_data_spaces",
    "summarise_open_loop_errors",
]


def model_class(name: str) -> type:
    """The world-model class registered as ``name``.

    Raises:
        UnknownNameError: no such name; the message suggests the closest ones.
        PluginError: the entry point fails to import or is not a world-model class.
    """
    return plugins.load(GROUP, name, check=check_world_model_class)


def make(name: str, **kwargs: Any) -> WorldModel:
    """Build the world model registered as ``name`` (``"mlp"``, ``"recurrent"``, a plugin's) with ``kwargs``."""
    return model_class(name)(**kwargs)


def available() -> list[str]:
    """Names of all registered world models, built-in and from plugins."""
    return plugins.available(GROUP)


def load_model(directory: str | Path, **kwargs: Any) -> WorldModel:
    """Load a saved model of any registered class; the class comes from its ``model.json``.

    ``kwargs`` (such as ``device="cpu"``) go to the class's ``load``.
    """
    metadata = read_metadata(directory)
    try:
        return model_class(metadata["class"]).load(directory, **kwargs)
    except ValueError as error:  # say which model, once
        if str(directory) in str(error):
            raise
        raise ValueError(f"{directory}: {error}") from error
