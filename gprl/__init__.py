"""gprl: interpretable control policies as short equations, found by genetic programming on world models.

The public API; everything else is importable from its module but may change.
"""

from __future__ import annotations

from typing import Any

from gprl.threads import prefer_passive_waiting

prefer_passive_waiting()  # before anything loads torch: OpenMP reads its wait policy once

__version__ = "0.1.0"

# Lazy re-exports keep `import gprl` (and `gprl --help`) fast: torch, sympy, DEAP, pandas and
# gymnasium load on first use of a name that needs them.
_EXPORTS = {
    "Transitions": "gprl.data",
    "collect_transitions": "gprl.data",
    "MLPWorldModel": "gprl.models.mlp",
    "RecurrentWorldModel": "gprl.models.recurrent",
    "TrueDynamicsModel": "gprl.models.true_dynamics",
    "GPRL": "gprl.search.estimator",
    "SymbolicRegressor": "gprl.regression.estimator",
    "ParetoFront": "gprl.front",
    "FrontEntry": "gprl.front",
    "Policy": "gprl.policy",
    "load_front": "gprl.front",
    "NotFittedError": "gprl.exceptions",
    "evaluate": "gprl.evaluation",
    "get_benchmark": "gprl.envs.registry",
    "RayBackend": "gprl.distributed.ray_backend",  # imports Ray only when it connects
}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str) -> Any:
    module_name = _EXPORTS.get(name)
    if module_name is None:
        raise AttributeError(f"module 'gprl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module_name), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
