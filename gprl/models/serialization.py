"""Save and load world models as tensors plus JSON, never as pickled objects.

A saved model is a directory with two files:

* ``weights.pt``: ``torch.save`` of a flat ``dict[str, Tensor]``, read back with
  ``torch.load(..., weights_only=True)``, which refuses anything but tensors and plain
  containers, so loading a model from an untrusted source cannot run code;
* ``model.json``: the registry name of the class (``"class": "mlp"``, what
  :func:`gprl.models.load_model` dispatches on), the constructor parameters and whatever
  else the class needs to rebuild itself (state names, normalisation, errors).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gprl.atomic import write_atomically, write_text_atomically
from gprl.versions import check_format_version

WEIGHTS_FILE = "weights.pt"
METADATA_FILE = "model.json"
FORMAT_VERSION = 1


def save_model(
    directory: str | Path,
    class_name: str,
    metadata: dict[str, Any],
    tensors: dict[str, torch.Tensor],
) -> Path:
    """Write ``tensors`` and ``metadata`` (plus ``class`` and ``format_version``) into ``directory``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for name, value in tensors.items():
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"only tensors can be saved as weights; {name!r} is a {type(value).__name__}.")
    document = {"class": class_name, "format_version": FORMAT_VERSION, **to_json_value(metadata)}
    weights = {name: value.detach().cpu().contiguous() for name, value in tensors.items()}
    # Each file replaced whole (a killed save leaves the old model or none, never half of one).
    write_atomically(directory / WEIGHTS_FILE, lambda path: _save_tensors(weights, path))
    write_text_atomically(directory / METADATA_FILE, json.dumps(document, indent=2, allow_nan=True))
    return directory


def _save_tensors(tensors: dict[str, torch.Tensor], path: str) -> None:
    """``torch.save`` through an open file: the archive's inner names then do not depend on
    the (temporary) file name, so equal tensors always give byte-identical files."""
    with open(path, "wb") as handle:
        torch.save(tensors, handle)


def read_metadata(directory: str | Path) -> dict[str, Any]:
    """Read ``model.json`` of a saved model.

    Raises:
        FileNotFoundError: the directory holds no saved model.
        ValueError: the file is not a JSON object with a ``class`` entry.
    """
    path = Path(directory) / METADATA_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"no saved world model in {str(directory)!r}: {METADATA_FILE} is missing "
            "(save one with model.save(directory))."
        )
    document = json.loads(path.read_text())
    if not isinstance(document, dict) or "class" not in document:
        raise ValueError(f"{path} is not a gprl model description: expected a JSON object with a 'class' entry.")
    check_format_version(document.get("format_version", FORMAT_VERSION), FORMAT_VERSION, str(path),
                         label="model format", verb="load")
    return document


def read_model(directory: str | Path, class_name: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """Read metadata and tensors of a model saved as ``class_name``.

    Raises:
        ValueError: the directory holds a model of another class, or the weights file holds
            something other than a dict of tensors.
    """
    metadata = read_metadata(directory)
    if metadata["class"] != class_name:
        raise ValueError(
            f"{str(directory)!r} holds a {metadata['class']!r} model, not a {class_name!r} one; "
            "load it with gprl.models.load_model(directory), which picks the class."
        )
    weights = Path(directory) / WEIGHTS_FILE
    try:
        tensors = torch.load(weights, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"{weights} is missing; the model directory is incomplete (save the model again).") from None
    except Exception as error:  # a truncated or foreign file: torch raises RuntimeError, UnpicklingError, EOFError
        raise ValueError(f"{weights} is not a readable weights file ({' '.join(str(error).split())[:160]}); "
                         "save the model again.") from None
    if not isinstance(tensors, dict) or not all(
        isinstance(name, str) and isinstance(value, torch.Tensor) for name, value in tensors.items()
    ):
        raise ValueError(f"{Path(directory) / WEIGHTS_FILE} must hold a dict of named tensors.")
    return metadata, tensors


RUNTIME_ONLY_PARAMETERS = ("progress", "verbose")  # how a fit was watched, not what it learned


def saved_parameters(metadata: dict[str, Any], model_class: type, directory: str | Path) -> dict[str, Any]:
    """The constructor parameters a saved model was built with, checked against its class.

    Progress settings are dropped (a loaded model does not train; files from before
    ``progress`` replaced ``verbose`` still load). Any other key the class does not take is
    refused, so a file cannot pass arbitrary arguments to a constructor.
    """
    import inspect

    parameters = {k: v for k, v in dict(metadata.get("parameters") or {}).items() if k not in RUNTIME_ONLY_PARAMETERS}
    accepted = inspect.signature(model_class).parameters
    unknown = sorted(set(parameters) - set(accepted))
    if unknown:
        raise ValueError(
            f"{Path(directory) / 'model.json'}: parameters {unknown[:6]} are not arguments of "
            f"{model_class.__name__}; was the model saved by another class or a newer gprl?"
        )
    return parameters


def to_json_value(value: Any) -> Any:
    """Convert tuples, numpy scalars/arrays and DataFrames into plain JSON values."""
    if isinstance(value, dict):
        return {str(key): to_json_value(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json_value(item) for item in value]
    if isinstance(value, np.ndarray):
        return to_json_value(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, torch.Tensor):
        return to_json_value(value.tolist())
    if hasattr(value, "to_dict") and hasattr(value, "columns"):  # a DataFrame
        return to_json_value(value.to_dict(orient="records"))
    if isinstance(value, float) and not math.isfinite(value):
        return value  # json writes NaN/Infinity, and reads them back
    return value
