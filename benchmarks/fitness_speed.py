"""Seconds per generation of model-based fitness at the paper's cart-pole scale.

Measures :class:`gprl.search.fitness.ModelReturn` on a population of 1000 policies, 1000 start
states drawn from the batch data ("data" protocol: about 84 % have already failed and are
absorbed at once) and T = 100 steps in a trained CPB ``MLPWorldModel``, with a breakdown into
cache keys, compilation, interpreter, world model and bookkeeping. For comparison it times
two slower ways on a small sample and scales them up:

* ``naive_deap``: ``deap.gp.compile`` per tree, one start state at a time, one model call
  per step (what a DEAP evaluation function does out of the box);
* ``per_individual``: the compiled tree on numpy arrays and one batched model call per
  individual and step.

Two populations: ``random`` (a first generation from the grow initialiser; most policies
fail quickly) and ``balancing`` (perturbed LQR laws that keep the pole up; every live
rollout runs the whole horizon: the expensive late-generation case).

    python benchmarks/fitness_speed.py --threads 2 --output fitness_speed.jsonl
    python benchmarks/fitness_speed.py --quick

Every measurement is one JSON line (stdout, and appended to ``--output``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from deap import gp

from gprl.cli.bench import LQR_GAIN, balancing_population  # noqa: F401 - shared with `gprl bench`
from gprl.cli.timers import naive_deap_seconds_per_rollout

from gprl.data import Transitions, collect_transitions
from gprl.data.start_states import sample_start_states
from gprl.search.fitness import ModelReturn
from gprl.gp.individual import PolicyIndividual
from gprl.gp.init import GrowInitializer
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import default_primitive_set
from gprl.models.mlp import MLPWorldModel

logger = logging.getLogger("fitness_speed")



@dataclass(frozen=True)
class FitnessSpeed:
    """Paper-scale CPB fitness timing."""

    population_size: int = 1000
    n_start_states: int = 1000
    horizon: int = 100
    gamma: float = 0.97
    protocol: str = "data"
    n_transitions: int = 10_000
    n_generations: int = 3  # timed generations per population (after one warm-up)
    populations: tuple[str, ...] = ("random", "balancing")
    methods: tuple[str, ...] = ("population", "per_individual", "naive_deap")
    naive_individuals: int = 5  # sample sizes of the slow reference methods
    naive_start_states: int = 50
    per_individual_sample: int = 20
    threads: int = 2
    device: str = "cpu"
    model_dir: str | None = None  # default ~/.cache/gprl/fitness_speed/cpb-<n_transitions>-<seed>
    seed: int = 0
    output: str | None = None


QUICK = {"population_size": 100, "n_start_states": 100, "n_generations": 1, "naive_start_states": 5,
         "per_individual_sample": 5, "n_transitions": 2000}


CHOICES = {"populations": ("random", "balancing"), "methods": ("population", "per_individual", "naive_deap")}


def parse_arguments(argv: list[str] | None) -> FitnessSpeed:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field in dataclasses.fields(FitnessSpeed):
        flag = "--" + field.name.replace("_", "-")
        if field.name in CHOICES:
            parser.add_argument(flag, nargs="+", choices=CHOICES[field.name], default=None)
        else:
            kind = {"int": int, "float": float, "str": str, "str | None": str}[field.type]
            parser.add_argument(flag, type=kind, default=None)
    parser.add_argument("--quick", action="store_true", help="a small run for smoke tests")
    arguments = vars(parser.parse_args(argv))
    overrides = dict(QUICK) if arguments.pop("quick") else {}
    overrides.update({name: value for name, value in arguments.items() if value is not None})
    for name in CHOICES:
        if name in overrides:
            overrides[name] = tuple(overrides[name])
    return FitnessSpeed(**overrides)


def world_model(config: FitnessSpeed) -> tuple[MLPWorldModel, Transitions]:
    """The trained CPB model and its data, loaded from ``model_dir`` when present."""
    directory = Path(config.model_dir) if config.model_dir else (
        Path.home() / ".cache" / "gprl" / "fitness_speed" / f"cpb-{config.n_transitions}-{config.seed}"
    )  # trained once, then reused
    data_path = directory / "transitions.parquet"
    if (directory / "model").exists() and data_path.exists():
        return MLPWorldModel.load(directory / "model", device=config.device), Transitions.load(data_path)
    logger.info("collecting %d CPB transitions and training the MLP world model", config.n_transitions)
    data = collect_transitions("gprl/CartPole-v0", config.n_transitions, seed=config.seed)
    model = MLPWorldModel(seed=config.seed, device=config.device).fit(data)
    directory.mkdir(parents=True, exist_ok=True)
    model.save(directory / "model")
    data.save(data_path)
    return model, data


def random_population(primitive_set, size: int, rng: np.random.Generator) -> list[PolicyIndividual]:
    initializer = GrowInitializer()
    return [initializer(primitive_set, rng) for _ in range(size)]


def time_population(config, model, starts, primitive_set, population) -> dict:
    """Median seconds per generation of ``ModelReturn`` (fresh, uncached) and its breakdown."""
    records = []
    for generation in range(config.n_generations + 1):
        fitness = ModelReturn(
            model, starts, primitive_set=primitive_set, horizon=config.horizon, gamma=config.gamma, cache=False
        )
        cpu_started = time.process_time()
        fitness(population)
        if generation > 0:  # the first run pays for first-touch memory and lazy imports
            # CPU seconds of this process (all its threads): on a shared machine wall time
            # also counts other people's work, CPU time does not.
            records.append({**fitness.stats.as_dict(), "cpu_seconds": time.process_time() - cpu_started})
    median = {key: statistics.median(record[key] for record in records) for key in records[0]}
    return {"seconds_per_generation": median["seconds"], **{f"median_{key}": value for key, value in median.items()}}


def time_naive_deap(config, model, starts, primitive_set, population) -> dict:
    """One start state and one model call at a time with ``gp.compile``; scaled to the full size."""
    timing = naive_deap_seconds_per_rollout(
        model, primitive_set, population[: config.naive_individuals], starts[: config.naive_start_states],
        config.horizon, config.gamma,
    )
    n_rollouts = config.population_size * config.n_start_states
    return {"seconds_per_generation": timing["seconds_per_rollout"] * n_rollouts, "sample_seconds": timing["seconds"],
            "scale": n_rollouts / (timing["individuals"] * timing["start_states"])}


def time_per_individual(config, model, starts, primitive_set, population) -> dict:
    """``gp.compile`` on numpy columns, one batched model call per individual and step."""
    sample = population[: config.per_individual_sample]
    discounts = config.gamma ** np.arange(config.horizon)
    started = time.perf_counter()
    for individual in sample:
        policy = gp.compile(individual[0], primitive_set.pset)
        state = torch.as_tensor(starts, dtype=torch.float32)
        done = torch.zeros(len(state), dtype=torch.bool)
        frozen_reward = torch.zeros(len(state))
        total = np.zeros(len(state))
        for step in range(config.horizon):
            with np.errstate(all="ignore"):
                action = np.asarray(policy(*state.numpy().T), dtype=np.float32)
            action = torch.from_numpy(np.broadcast_to(action, (len(state),)).copy()).unsqueeze(1)
            next_state, reward, terminal = model.step(state, action)
            reward = torch.where(done, frozen_reward, reward)  # absorbed rollouts repeat their reward
            total += discounts[step] * reward.numpy()
            state = torch.where(done.unsqueeze(1), state, next_state)
            frozen_reward = torch.where(done, frozen_reward, reward)
            done |= terminal
            if bool(done.all()):
                total += frozen_reward.numpy() * discounts[step + 1 :].sum()
                break
    seconds = time.perf_counter() - started
    scale = config.population_size / len(sample)
    return {"seconds_per_generation": seconds * scale, "sample_seconds": seconds, "scale": scale}


def _load_average() -> float | None:
    """1-minute load average (Unix): wall times are only comparable at low load."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def main(argv: list[str] | None = None) -> list[dict]:
    config = parse_arguments(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    model, data = world_model(config)
    primitive_set = default_primitive_set(model.state_names)
    starts = sample_start_states("data" if config.protocol == "data" else "initial", transitions=data,
                                 physics=getattr(model, "physics_", None), n=config.n_start_states, rng=rng)
    environment = {
        "benchmark": "fitness_speed",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "device": config.device,
        "machine": platform.processor() or platform.machine(),
        "config": dataclasses.asdict(config),
    }
    records = []
    for name in config.populations:
        build = random_population if name == "random" else balancing_population
        population = build(primitive_set, config.population_size, rng)
        timers = {"population": time_population, "per_individual": time_per_individual, "naive_deap": time_naive_deap}
        for method in config.methods:
            timer = timers[method]
            load_before = _load_average()
            record = {**environment, "population": name, "method": method,
                      **timer(config, model, starts, primitive_set, population),
                      "load_average_1min": [load_before, _load_average()]}
            records.append(record)
            line = json.dumps(record)
            print(line, flush=True)
            if config.output:
                with open(config.output, "a", encoding="utf-8") as stream:
                    stream.write(line + "\n")
    return records


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
