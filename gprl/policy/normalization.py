"""Input normalisation of a policy: ``(x - mean) / std`` per base variable name.

Policies found on normalised inputs carry their normalisation, so the expression in a front
file applies to raw observations only through it. The front file stores it as
``{"mean": {name: value}, "std": {name: value}}``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = ["Normalization", "finite_number"]


@dataclass(frozen=True)
class Normalization:
    """Input normalisation ``(x - mean[name]) / std[name]`` per base variable name."""

    mean: Mapping[str, float]
    std: Mapping[str, float]

    def __post_init__(self) -> None:
        if not isinstance(self.mean, Mapping) or not isinstance(self.std, Mapping):
            raise TypeError(
                f"normalization mean and std must be mappings name -> value, got "
                f"{type(self.mean).__name__} and {type(self.std).__name__}."
            )
        if set(self.mean) != set(self.std):
            raise ValueError(
                f"normalization mean and std must name the same variables, got "
                f"{sorted(self.mean)} and {sorted(self.std)}."
            )
        mean, std = {}, {}
        for name in self.mean:
            mean[name] = finite_number(self.mean[name], f"normalization mean of {name!r}")
            std[name] = finite_number(self.std[name], f"normalization std of {name!r}")
            if std[name] <= 0:
                raise ValueError(f"normalization std of {name!r} must be > 0, got {std[name]!r}.")
        object.__setattr__(self, "mean", MappingProxyType(mean))
        object.__setattr__(self, "std", MappingProxyType(std))

    def __hash__(self) -> int:
        return hash((tuple(sorted(self.mean.items())), tuple(sorted(self.std.items()))))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Normalization):
            return NotImplemented
        return dict(self.mean) == dict(other.mean) and dict(self.std) == dict(other.std)

    def __reduce__(self) -> tuple[Any, ...]:
        return (Normalization, (dict(self.mean), dict(self.std)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Mapping[str, float]]) -> Normalization:
        """Build from the front-file form ``{"mean": {name: value}, "std": {name: value}}``."""
        if not isinstance(data, Mapping) or set(data) != {"mean", "std"}:
            found = sorted(data) if isinstance(data, Mapping) else type(data).__name__
            raise ValueError(
                f"normalization must be {{'mean': {{name: value}}, 'std': {{name: value}}}}, "
                f"got {found}."
            )
        return cls(data["mean"], data["std"])

    def to_dict(self) -> dict[str, dict[str, float]]:
        """The front-file form."""
        return {"mean": dict(self.mean), "std": dict(self.std)}


def finite_number(value: object, label: str) -> float:
    """``value`` as a float, refusing non-numbers and non-finite numbers (named by ``label``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{label} must be a number, got {type(value).__name__} {value!r}.")
    if not math.isfinite(float(value)):
        raise ValueError(f"{label} must be finite, got {value!r}.")
    return float(value)
