"""The paper's baselines, registered like every other extension (entry-point group ``gprl.baselines``).

* ``nn-policy``: :class:`~gprl.baselines.nn_policy.NeuralPolicyBaseline`, the paper's
  non-interpretable NN policy, trained on the same world model with the equations' fitness.
"""

from __future__ import annotations

from typing import Any

from gprl import plugins

__all__ = ["available_baselines", "get_baseline"]

GROUP = "gprl.baselines"


def available_baselines() -> list[str]:
    """Names registered in the ``gprl.baselines`` entry-point group."""
    return plugins.available(GROUP)


def get_baseline(name: str) -> Any:
    """The baseline class registered as ``name`` (e.g. ``"nn-policy"``)."""
    return plugins.load(GROUP, name, check=_baseline_problem)


def _baseline_problem(loaded: object) -> str | None:
    if not (isinstance(loaded, type) and callable(getattr(loaded, "fit", None))):
        return f"expected a class with a fit method, got {type(loaded).__name__} {loaded!r}"
    return None
