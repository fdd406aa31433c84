"""Experiment settings per benchmark and scale: the one table ``gprl run``, the examples and ``gprl bench`` read.

Library defaults live in the constructor signatures (``GPRL``, ``MLPWorldModel``, ...); this
table holds only what an *experiment* chooses on top of them: data size, world model,
population, generations, start states and evaluation size, at three scales:

* ``"paper"``: the GPRL paper's settings (Hein, Udluft & Runkler 2018, Table 2 and §4);
* ``"quick"``: minutes on a laptop, for a first look;
* ``"smoke"``: seconds, every step runs but nothing is meaningful (CI, ``--quick`` examples).

Any other gymnasium env gets the generic rows (:data:`GENERIC`), with start states from the
data because gprl cannot sample its start distribution. ``gprl run BENCHMARK --scale S
--show-config`` prints the resolved settings.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gprl.envs.registry import Benchmark, get_benchmark
from gprl.versions import check_format_version

SCALES = ("smoke", "quick", "paper")
CONFIG_FORMAT_VERSION = 1  # of config.json
MAX_CONFIG_BYTES = 1 << 20  # a config.json is a few hundred bytes; bound what a file may make us read

__all__ = ["GENERIC", "SCALES", "ExperimentSettings", "experiment_settings", "sr_settings"]


EVALUATION_SEED_OFFSET = 1_000_003  # default evaluation start states are never the search's


@dataclass(frozen=True)
class ExperimentSettings:
    """One GPRL experiment: data, world model, search and evaluation.

    Attributes:
        benchmark: the benchmark's id (``get_benchmark(name).id``).
        scale: ``"smoke"``, ``"quick"`` or ``"paper"`` (where the other values came from).
        seed: seeds the data, the model and the search.
        n_transitions: batch transitions to collect; None for the benchmark's protocol size.
        world_model: registered world-model name (``gprl.world_models``).
        hidden_sizes: hidden layers of each per-variable MLP; None for the model's default.
        max_epochs: world-model training epochs; None for the model's default.
        population_size: GP individuals per generation.
        n_generations: generations after the initial population.
        n_start_states: model rollouts scoring each policy.
        start_states: where model rollouts start: ``"initial"`` or ``"data"``.
        horizon: rollout length T; None for the benchmark's.
        gamma: discount γ; None for the benchmark's (the paper's stated 0.985 / 0.97).
        quality: instead of gamma, γ = quality^(1/(T−1)) (the paper's formula, q = 0.05).
        local_search: ``"best"`` (the paper's) or ``"tournament"`` (see ``GPRL``).
        n_mutation_copies: copies per terminal mutation; None for N·r_a (the paper's).
        normalize_inputs: ``"data"``, ``"none"`` or a benchmark's named constants (``"paper"``
            for the IB); None for the default (data statistics for history models only).
        constant_probability: chance that a new random float leaf is a constant; None: uniform.
        n_eval_start_states: real episodes scoring each front entry.
        eval_seed: seeds those real start states; None for ``seed`` + 1,000,003, never a search's
            own. ``gprl reproduce`` gives all runs of an experiment the shared seed's, so that
            every run and both baselines are scored on the same held-out starts.
        checkpoint_every: generations between checkpoints.
        max_seconds: also stop the search after this wall time of one invocation (a resumed run
            gets it afresh); None for no limit.
    """

    benchmark: str
    scale: str = "quick"
    seed: int = 0
    n_transitions: int | None = None
    world_model: str = "mlp"
    hidden_sizes: tuple[int, ...] | None = None
    max_epochs: int | None = None
    population_size: int = 100
    n_generations: int = 40
    n_start_states: int = 1000
    start_states: str = "initial"
    horizon: int | None = None
    gamma: float | None = None
    quality: float | None = None
    local_search: str = "best"
    n_mutation_copies: int | None = None
    normalize_inputs: str | None = None
    constant_probability: float | None = None
    n_eval_start_states: int = 1000
    eval_seed: int | None = None
    checkpoint_every: int = 5
    max_seconds: float | None = None

    def replace(self, **changes: Any) -> ExperimentSettings:
        """A copy with ``changes`` applied; unknown names are refused with the known ones."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            known = ", ".join(f.name for f in dataclasses.fields(self))
            raise ValueError(f"unknown experiment setting(s) {', '.join(unknown)}; settings are {known}.")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON-ready values (tuples as lists), with the ``format_version`` of
        ``config.json`` so that a later gprl's file is refused rather than misread."""
        values = {key: list(value) if isinstance(value, tuple) else value
                  for key, value in dataclasses.asdict(self).items()}
        return {**values, "format_version": CONFIG_FORMAT_VERSION}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, source: str = "the run settings") -> ExperimentSettings:
        """Settings saved by :meth:`to_dict` (a run directory's ``config.json``, named ``source``
        in messages; a file without ``format_version`` is from before it had one: version 1).

        Raises:
            ValueError: a key that is not a setting, no benchmark, or a newer format.
        """
        if not isinstance(values, Mapping) or "benchmark" not in values:
            raise ValueError(f"{source}: experiment settings need at least a benchmark, got {str(values)[:80]}.")
        values = dict(values)
        check_format_version(values.pop("format_version", None), CONFIG_FORMAT_VERSION, source, missing=1)
        if values.get("hidden_sizes") is not None:
            values["hidden_sizes"] = tuple(values["hidden_sizes"])
        return cls(benchmark=values.pop("benchmark")).replace(**values)

    @classmethod
    def read(cls, path: str | Path) -> ExperimentSettings:
        """The settings in a run directory's ``config.json`` (or the file ``path`` itself).

        Raises:
            FileNotFoundError: no such file.
            ValueError: the file is too large, not JSON, or not settings; the message names it.
        """
        path = Path(path)
        if path.is_dir():
            path = path / "config.json"
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ValueError(f"{path}: {path.stat().st_size} bytes is too large for run settings "
                             f"(at most {MAX_CONFIG_BYTES}).")
        try:
            values = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"{path}: not valid JSON settings ({error}).") from error
        return cls.from_dict(values, source=str(path))

    def evaluation_seed(self) -> int:
        """The seed of the real-plant start states (see ``eval_seed``)."""
        return self.seed + EVALUATION_SEED_OFFSET if self.eval_seed is None else self.eval_seed

    def model_options(self) -> dict[str, Any]:
        """Constructor arguments of the world model that this experiment sets."""
        options: dict[str, Any] = {"seed": self.seed}
        if self.hidden_sizes is not None:
            options["hidden_sizes"] = self.hidden_sizes
        if self.max_epochs is not None:
            options["max_epochs"] = self.max_epochs
        return options

    def search_options(self) -> dict[str, Any]:
        """Constructor arguments of :class:`gprl.GPRL` that this experiment sets."""
        return {
            "population_size": self.population_size,
            "n_generations": self.n_generations,
            "n_start_states": self.n_start_states,
            "start_states": self.start_states,
            "horizon": self.horizon,
            "gamma": self.gamma,
            "quality": self.quality,
            "local_search": self.local_search,
            "n_mutation_copies": self.n_mutation_copies,
            "normalize_inputs": False if self.normalize_inputs == "none" else self.normalize_inputs,
            "constant_probability": self.constant_probability,
            "max_seconds": self.max_seconds,
            "checkpoint_every": self.checkpoint_every,
            "seed": self.seed,
        }


_SMOKE = {"n_transitions": 1000, "hidden_sizes": (8,), "max_epochs": 10, "population_size": 20,
          "n_generations": 2, "n_start_states": 30, "n_eval_start_states": 30}

# (benchmark id, scale) -> the settings that differ from ExperimentSettings' defaults.
_TABLE: dict[tuple[str, str], dict[str, Any]] = {
    ("gprl/MountainCar-v0", "smoke"): {**_SMOKE, "horizon": 50},
    ("gprl/MountainCar-v0", "quick"): {"population_size": 100, "n_generations": 40, "n_start_states": 1000},
    # Table 2 ("Population/generations/training states for GPRL"): MC 100/1,000/1,000.
    ("gprl/MountainCar-v0", "paper"): {"population_size": 100, "n_generations": 1000, "n_start_states": 1000},
    ("gprl/CartPole-v0", "smoke"): {**_SMOKE, "horizon": 30, "start_states": "data"},
    ("gprl/CartPole-v0", "quick"): {"population_size": 200, "n_generations": 30, "n_start_states": 300,
                                    "start_states": "data"},
    # Table 2: CPB 1,000/1,000/1,000.
    ("gprl/CartPole-v0", "paper"): {"population_size": 1000, "n_generations": 1000, "n_start_states": 1000,
                                    "start_states": "data"},
    ("gprl/IndustrialBenchmark-v0", "smoke"): {"n_transitions": 3000, "max_epochs": 2, "population_size": 10,
                                               "n_generations": 1, "n_start_states": 10, "start_states": "data",
                                               "n_eval_start_states": 3, "world_model": "recurrent"},
    # [RECON] quick IB: the rolling model needs 100,000 transitions (on 20,000 the search exploits
    # it: model returns above the plant's, real costs above the zero action's), and a constant
    # at 30 % of the float leaves (not 1/181) finds set-point terms (results/issue-8/ib-searches).
    ("gprl/IndustrialBenchmark-v0", "quick"): {"population_size": 100, "n_generations": 30, "n_start_states": 50,
                                               "start_states": "data", "n_eval_start_states": 50,
                                               "n_transitions": 100_000, "world_model": "rolling",
                                               "constant_probability": 0.3},
    # Table 2: IB 1,000/1,000/100. [RECON] on the rolling model: the windowed one re-reads its
    # 30-step window every step (~17x the cost per row), which at 10^8 rows per generation
    # would make Table 2's 1,000 generations weeks here; pass --world-model recurrent for it.
    ("gprl/IndustrialBenchmark-v0", "paper"): {"population_size": 1000, "n_generations": 1000,
                                               "n_start_states": 100, "start_states": "data",
                                               "n_eval_start_states": 100, "world_model": "rolling",
                                               "constant_probability": 0.3},
}

# Any other gymnasium env: start states from the data (gprl cannot sample its start distribution).
GENERIC: dict[str, dict[str, Any]] = {
    "smoke": {**_SMOKE, "start_states": "data", "n_eval_start_states": 5},
    "quick": {"population_size": 100, "n_generations": 20, "n_start_states": 300, "start_states": "data",
              "n_eval_start_states": 100},
    "paper": {"population_size": 1000, "n_generations": 1000, "n_start_states": 1000, "start_states": "data",
              "n_eval_start_states": 1000},
}


def experiment_settings(benchmark: str | Benchmark, scale: str = "quick", *, seed: int = 0) -> ExperimentSettings:
    """The built-in settings of ``benchmark`` at ``scale``.

    Raises:
        ValueError: an unknown scale.
        UnknownNameError: an unknown benchmark (from the registry).
    """
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {', '.join(SCALES)}, got {scale!r}.")
    entry = get_benchmark(benchmark)
    row = _TABLE.get((entry.id, scale))
    if row is None:
        row = {**GENERIC[scale], "world_model": entry.world_model, "horizon": entry.horizon, "gamma": entry.gamma}
    return ExperimentSettings(benchmark=entry.id, scale=scale, seed=seed, **row)


# The baselines: the SR population / generations / samples of D̂, and the NN policy's CMA-ES
# iterations (the paper gives no count: 2,000 at paper scale, where our CPB net stopped improving).
_SR_TABLE: dict[tuple[str, str], dict[str, int]] = {
    # Table 2 ("for symbolic regression"): MC 1,000/1,000/70,000.
    ("gprl/MountainCar-v0", "paper"): {"population_size": 1000, "n_generations": 1000, "n_samples": 70_000,
                                       "nn_generations": 2000},
    # Table 2: CPB 10,000/1,000/70,000; IB 10,000/1,000/100,000.
    ("gprl/CartPole-v0", "paper"): {"population_size": 10_000, "n_generations": 1000, "n_samples": 70_000,
                                    "nn_generations": 2000},
    ("gprl/IndustrialBenchmark-v0", "paper"): {"population_size": 10_000, "n_generations": 1000,
                                               "n_samples": 100_000, "nn_generations": 2000},
}
_SR_GENERIC = {
    "smoke": {"population_size": 20, "n_generations": 2, "n_samples": 2000, "nn_generations": 3},
    "quick": {"population_size": 500, "n_generations": 30, "n_samples": 20_000, "nn_generations": 150},
    "paper": {"population_size": 1000, "n_generations": 1000, "n_samples": 70_000, "nn_generations": 2000},
}


def sr_settings(benchmark: str | Benchmark, scale: str = "quick") -> dict[str, int]:
    """The baselines' sizes: SR population, generations and D̂ samples (Table 2 at ``paper``), and
    ``nn_generations``, the NN policy's CMA-ES iterations."""
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {', '.join(SCALES)}, got {scale!r}.")
    return dict(_SR_TABLE.get((get_benchmark(benchmark).id, scale), _SR_GENERIC[scale]))
