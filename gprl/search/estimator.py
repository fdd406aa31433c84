"""GPRL: the generational loop of genetic programming on a world model.

Each generation builds a new population from the last one in the paper's order and ratios
(Hein, Udluft & Runkler 2018): subtree crossover of tournament winners (0.45),
reproduction (0.05), automatic cancellation (0.1), Gaussian terminal mutation as local
search (0.1) and new random individuals (0.3). Every new policy is scored by its model
return; the whole population is rolled out at once. A Pareto hall of fame keeps the best
policy of every complexity level. This is the only module that drives DEAP operators.
"""

from __future__ import annotations

import inspect
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gprl import plugins
from gprl.atomic import write_json_atomically
from gprl.search.checkpoint import (
    CHECKPOINT_FORMAT,
    generator_state,
    read_checkpoint,
    restore_generator,
)
from gprl.exceptions import NotFittedError
from gprl.front import FrontEntry, ParetoFront
from gprl.policy import Normalization, Policy
from gprl.data.start_states import sample_start_states
from gprl.search.fitness import ModelReturn
from gprl.gp.complexity import ComplexityWeights, TreeLimits, individual_complexity
from gprl.gp.individual import PolicyIndividual, fitness_value, tree_from_prefix_string
from gprl.gp.init import GrowInitializer
from gprl.gp.operators import (
    GaussianConstantMutation,
    NewRandom,
    Reproduction,
    SubtreeCrossover,
    TournamentSelection,
)
from gprl.gp.hall_of_fame import ParetoHallOfFame
from gprl.gp.primitive_set import PolicyPrimitiveSet, default_primitive_set
from gprl.gp.cache_key import SimplifiedKey
from gprl.gp.cancellation import AutoCancellation
from gprl.search.inputs import policy_inputs, policy_variables

logger = logging.getLogger(__name__)

Callback = Callable[["GenerationRecord"], bool | None]


@dataclass(frozen=True)
class GenerationRecord:
    """What one generation did; handed to callbacks and collected in ``history_``."""

    generation: int
    best_fitness: float
    best_complexity: float
    mean_fitness: float
    median_fitness: float
    n_invalid: int
    front_size: int
    n_evaluations: int
    n_cache_hits: int
    seconds: float
    best_per_complexity: dict[float, float] = field(repr=False)


class GPRL:
    """Genetic programming for reinforcement learning on a world model.

    Args:
        population_size: individuals per generation.
        n_generations: generations after the initial population (the main stopping rule).
        max_seconds: also stop after this wall time (not reproducible across machines).
        stagnation_generations: also stop when the best fitness has not improved for this many.
        crossover_rate, reproduction_rate, cancellation_rate, mutation_rate, new_random_rate:
            shares of each new population made by each operator; they must sum to 1.
        tournament_size: entrants per selection tournament.
        n_mutation_copies: copies proposed per terminal mutation; the best is kept if it
            beats the original.
        min_depth, max_depth, max_nodes, max_complexity: tree limits for every operator.
        complexity_weights: overrides of the paper's complexity table (by front-format name).
        primitives: ``"default"``, a registered primitive-set name (entry points
            ``gprl.primitives``) or a ``PolicyPrimitiveSet`` factory ``f(variable_names)``.
        operators: replace built-in operators by registered names (``gprl.operators``) or
            instances, keyed by ``selection``, ``crossover``, ``reproduction``,
            ``cancellation``, ``mutation``, ``init``.
        n_start_states: model rollouts per individual.
        start_states: ``"initial"`` (the benchmark's start distribution) or ``"data"``.
        horizon, gamma, quality, per_step: the return; default from the benchmark.
        normalize_inputs: feed policies (x − mean)/std of the data; default only for
            history models (the IB), where the paper does so.
        checkpoint_path, checkpoint_every: write a checkpoint every N generations.
        callbacks: called with each ``GenerationRecord``; returning True stops the run.
        seed: the single source of randomness of the run.
        progress: show a progress bar; verbose: log each generation.
    """

    def __init__(
        self,
        *,
        population_size: int = 100,
        n_generations: int = 100,
        max_seconds: float | None = None,
        stagnation_generations: int | None = None,
        crossover_rate: float = 0.45,
        reproduction_rate: float = 0.05,
        cancellation_rate: float = 0.1,
        mutation_rate: float = 0.1,
        new_random_rate: float = 0.3,
        tournament_size: int = 3,
        n_mutation_copies: int = 5,
        min_depth: int = 1,
        max_depth: int = 5,
        max_nodes: int = 100,
        max_complexity: float = 100,
        complexity_weights: Mapping[str, float] | None = None,
        primitives: str | Callable[[Sequence[str]], PolicyPrimitiveSet] = "default",
        operators: Mapping[str, Any] | None = None,
        n_start_states: int = 1000,
        start_states: str = "initial",
        horizon: int | None = None,
        gamma: float | None = None,
        quality: float | None = None,
        per_step: bool | None = None,
        normalize_inputs: bool | None = None,
        checkpoint_path: str | Path | None = None,
        checkpoint_every: int = 10,
        callbacks: Sequence[Callback] = (),
        seed: int | None = 0,
        progress: bool = False,
        verbose: bool = False,
    ) -> None:
        self.population_size = population_size
        self.n_generations = n_generations
        self.max_seconds = max_seconds
        self.stagnation_generations = stagnation_generations
        self.crossover_rate = crossover_rate
        self.reproduction_rate = reproduction_rate
        self.cancellation_rate = cancellation_rate
        self.mutation_rate = mutation_rate
        self.new_random_rate = new_random_rate
        self.tournament_size = tournament_size
        self.n_mutation_copies = n_mutation_copies
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.max_nodes = max_nodes
        self.max_complexity = max_complexity
        self.complexity_weights = complexity_weights
        self.primitives = primitives
        self.operators = operators
        self.n_start_states = n_start_states
        self.start_states = start_states
        self.horizon = horizon
        self.gamma = gamma
        self.quality = quality
        self.per_step = per_step
        self.normalize_inputs = normalize_inputs
        self.checkpoint_path = checkpoint_path
        self.checkpoint_every = checkpoint_every
        self.callbacks = callbacks
        self.seed = seed
        self.progress = progress
        self.verbose = verbose

    # ------------------------------------------------------------------ public API
    def fit(self, model: Any, transitions: Any, *, physics: Any = None, resume: bool = False) -> GPRL:
        """Search policy equations for ``model`` (trained on ``transitions``); returns ``self``.

        Args:
            physics: the benchmark physics for ``start_states="initial"`` and default
                horizon/discount (built from ``transitions.benchmark`` when omitted).
            resume: continue from ``checkpoint_path`` instead of starting afresh.

        Sets ``pareto_front_``, ``hall_of_fame_``, ``history_``, ``front_history_``,
        ``population_``, ``primitive_set_``, ``fitness_stats_`` and ``start_states_``.
        """
        self._validate()
        run = _Run(self, model, transitions, physics)
        if resume:
            run.restore(read_checkpoint(self._checkpoint_file()))
        else:
            run.initialise()
        run.evolve()
        self.pareto_front_ = run.pareto_front()
        self.hall_of_fame_ = run.hall_of_fame
        self.primitive_set_ = run.primitive_set
        self.history_, self.front_history_ = run.histories()
        self.population_ = run.population
        self.fitness_stats_ = run.fitness.stats
        self.start_states_ = run.start_states
        return self

    def _checkpoint_file(self) -> Path:
        if self.checkpoint_path is None:
            raise ValueError("resume=True needs checkpoint_path=...; pass the file the run was writing.")
        return Path(self.checkpoint_path)

    def _validate(self) -> None:
        for name in ("population_size", "tournament_size", "n_mutation_copies", "n_start_states", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}.")
        if isinstance(self.n_generations, bool) or not isinstance(self.n_generations, int) or self.n_generations < 0:
            raise ValueError(f"n_generations must be an int >= 0, got {self.n_generations!r}.")
        rates = self.rates()
        if any(rate < 0 for rate in rates.values()) or not math.isclose(sum(rates.values()), 1.0, abs_tol=1e-9):
            listed = ", ".join(f"{name}={rate}" for name, rate in rates.items())
            raise ValueError(f"operator rates must be non-negative and sum to 1, got {listed} (sum {sum(rates.values())}).")
        if self.start_states not in ("initial", "data"):
            raise ValueError(f"start_states must be 'initial' or 'data', got {self.start_states!r}.")

    def rates(self) -> dict[str, float]:
        """The operator shares by name."""
        return {
            "crossover_rate": self.crossover_rate,
            "reproduction_rate": self.reproduction_rate,
            "cancellation_rate": self.cancellation_rate,
            "mutation_rate": self.mutation_rate,
            "new_random_rate": self.new_random_rate,
        }

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters (for saving next to results)."""
        return {name: getattr(self, name) for name in _PARAMETER_NAMES}

    def __getattr__(self, name: str) -> Any:
        if name.endswith("_") and not name.startswith("_"):
            raise NotFittedError(f"GPRL has no {name} yet; call GPRL(...).fit(model, transitions) first.")
        raise AttributeError(name)


_PARAMETER_NAMES = tuple(name for name in inspect.signature(GPRL.__init__).parameters if name != "self")


def operator_counts(population_size: int, rates: Mapping[str, float]) -> dict[str, int]:
    """How many individuals each operator makes; crossover gets an even count, new random the rest."""
    crossover = 2 * round(rates["crossover_rate"] * population_size / 2)
    counts = {
        "crossover": crossover,
        "reproduction": round(rates["reproduction_rate"] * population_size),
        "cancellation": round(rates["cancellation_rate"] * population_size),
        "mutation": round(rates["mutation_rate"] * population_size),
    }
    while sum(counts.values()) > population_size:  # rounding overshoot on tiny populations
        largest = max(counts, key=counts.get)
        counts[largest] -= 2 if largest == "crossover" else 1
    counts["new_random"] = population_size - sum(counts.values())
    return counts


class _Run:
    """The mutable state of one search; ``GPRL`` itself only holds parameters."""

    def __init__(self, search: GPRL, model: Any, transitions: Any, physics: Any) -> None:
        self.search = search
        self.model = model
        self.transitions = transitions
        self.benchmark = _benchmark_of(transitions)
        self.physics = physics if physics is not None else _physics_for(self.benchmark, transitions)
        self.history = int(getattr(model, "history", 0) or 0)
        self.n_actions = len(model.action_names)
        self.variables = policy_variables(model.state_names, self.history)
        self.primitive_set = _primitive_set(search.primitives, self.variables)
        weights = ComplexityWeights.for_primitive_set(self.primitive_set)
        self.weights = weights.updated(search.complexity_weights) if search.complexity_weights else weights
        self.limits = TreeLimits(search.max_depth, search.max_nodes, search.max_complexity)
        self.horizon, self.gamma, self.per_step = _return_settings(search, self.benchmark, self.physics, self.history)
        self.rng = np.random.default_rng(search.seed)
        start_rng = np.random.default_rng(self.rng.integers(2**63))
        self.start_states = sample_start_states(
            search.start_states,
            physics=self.physics,
            transitions=transitions,
            n=search.n_start_states,
            rng=start_rng,
            history=self.history,
        )
        normalize = search.normalize_inputs if search.normalize_inputs is not None else self.history > 0
        self.normalization = (transitions.state_mean(), transitions.state_std()) if normalize else None
        self.fitness = ModelReturn(
            model,
            self.start_states,
            primitive_set=self.primitive_set,
            horizon=self.horizon,
            gamma=self.gamma,
            per_step=self.per_step,
            normalization=self.normalization,
            input_names=self.variables,
            cache=True,
            cache_key=SimplifiedKey(self.primitive_set),
        )
        self._build_operators()
        self.hall_of_fame = ParetoHallOfFame(self.weights, primitive_set=self.primitive_set)
        self.population: list[PolicyIndividual] = []
        self.generation = 0
        self.records: list[GenerationRecord] = []
        self.best_so_far = -math.inf
        self.stagnant = 0
        self.seconds_elapsed = 0.0
        self._counted = (0, 0)  # evaluations and cache hits already attributed to a generation

    # ------------------------------------------------------------------ set-up
    def _build_operators(self) -> None:
        search = self.search
        chosen = dict(search.operators or {})
        # role -> (built-in class, constructor arguments every class of that role accepts)
        roles: dict[str, tuple[type, tuple, dict]] = {
            "init": (
                GrowInitializer,
                (search.min_depth, search.max_depth, search.max_nodes, search.max_complexity),
                {"complexity_weights": self.weights},
            ),
            "selection": (TournamentSelection, (search.tournament_size,), {}),
            "crossover": (SubtreeCrossover, (self.limits,), {"complexity_weights": self.weights}),
            "reproduction": (Reproduction, (), {}),
            "cancellation": (
                AutoCancellation,
                (self.primitive_set, self._check_inputs()),
                {"complexity_weights": self.weights, "limits": self.limits},
            ),
            "mutation": (GaussianConstantMutation, (search.n_mutation_copies,), {}),
        }
        unknown = sorted(set(chosen) - set(roles))
        if unknown:
            raise ValueError(f"unknown operator role(s) {', '.join(unknown)}; roles are {', '.join(sorted(roles))}.")
        self.operators = {}
        for role, (default_class, args, kwargs) in roles.items():
            choice = chosen.get(role, default_class)
            if isinstance(choice, str):
                choice = plugins.load("gprl.operators", choice, check=_check_operator_class)
            self.operators[role] = choice(*args, **kwargs) if isinstance(choice, type) else _checked_operator(role, choice)
        self.new_random = NewRandom(self.operators["init"])

    def _check_inputs(self) -> np.ndarray:
        """Inputs that auto-cancellation must keep the actions unchanged on: start and data states."""
        data_rows = np.random.default_rng(0).choice(len(self.transitions), size=min(500, len(self.transitions)), replace=False)
        pool = self.transitions.history_windows(self.history) if self.history else self.transitions.states
        observations = np.concatenate([self.start_states[:500], pool[data_rows]])
        return policy_inputs(observations, self.normalization)

    def initialise(self) -> None:
        started = time.perf_counter()
        self.population = [self.new_random(self.primitive_set, self.rng, self.n_actions) for _ in range(self.search.population_size)]
        self._evaluate(self.population)
        self._finish_generation(started)

    # ------------------------------------------------------------------ the loop
    def evolve(self) -> None:
        search = self.search
        bar = _progress_bar(search.progress, search.n_generations, self.generation)
        wall_started = time.perf_counter() - self.seconds_elapsed
        try:
            while self.generation < search.n_generations:
                if search.max_seconds is not None and time.perf_counter() - wall_started >= search.max_seconds:
                    logger.info("stopping: wall time %.0f s reached", search.max_seconds)
                    break
                if search.stagnation_generations is not None and self.stagnant >= search.stagnation_generations:
                    logger.info("stopping: no improvement for %d generations", self.stagnant)
                    break
                started = time.perf_counter()
                self.population = self._next_population()
                self.generation += 1
                record = self._finish_generation(started)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(
                        best=f"{record.best_fitness:.4g}",
                        front=record.front_size,
                        evals_per_s=f"{record.n_evaluations / max(record.seconds, 1e-9):.0f}",
                    )
                if self._checkpoint_due():
                    self.save_checkpoint(time.perf_counter() - wall_started)
                if any(callback(record) for callback in search.callbacks):
                    logger.info("stopping: a callback asked to")
                    break
        finally:
            if bar is not None:
                bar.close()
        if search.checkpoint_path is not None:
            self.save_checkpoint(time.perf_counter() - wall_started)

    def _next_population(self) -> list[PolicyIndividual]:
        """One generation in the paper's order: crossover, reproduction, cancellation, mutation, new."""
        counts = operator_counts(self.search.population_size, self.search.rates())
        select, rng = self.operators["selection"], self.rng
        offspring: list[PolicyIndividual] = []
        parents = select(self.population, counts["crossover"], rng)
        for first, second in zip(parents[0::2], parents[1::2]):
            offspring.extend(self.operators["crossover"](first, second, rng))
        offspring.extend(self.operators["reproduction"](winner, rng) for winner in select(self.population, counts["reproduction"], rng))
        offspring.extend(self.operators["cancellation"](winner, rng) for winner in select(self.population, counts["cancellation"], rng))
        originals = select(self.population, counts["mutation"], rng)
        proposals = [self.operators["mutation"](original, rng) for original in originals]
        fresh = [self.new_random(self.primitive_set, rng, self.n_actions) for _ in range(counts["new_random"])]
        # One batched evaluation for everything new, mutation proposals included.
        self._evaluate(offspring + [copy for copies in proposals for copy in copies] + fresh)
        improved = [
            GaussianConstantMutation.select_improvement(original, copies).copy() for original, copies in zip(originals, proposals)
        ]
        return offspring + improved + fresh

    def _evaluate(self, individuals: Sequence[PolicyIndividual]) -> None:
        pending = [individual for individual in individuals if not individual.fitness.valid]
        self._n_evaluated = len(pending)
        if not pending:
            return
        values = self.fitness(pending)
        for individual, value in zip(pending, values):
            individual.fitness.values = (float(value),)
        complexities = [individual_complexity(individual, self.weights) for individual in pending]
        self.hall_of_fame.update(pending, complexities)

    def _finish_generation(self, started: float) -> GenerationRecord:
        stats = self.fitness.stats
        fitnesses = np.array([fitness_value(individual) for individual in self.population])
        valid = fitnesses[fitnesses > self.fitness.invalid_fitness]
        entries = self.hall_of_fame.entries()
        best_complexity, best_fitness = max(((c, f) for c, f, _ in entries), key=lambda item: (item[1], -item[0]))
        record = GenerationRecord(
            generation=self.generation,
            best_fitness=best_fitness,
            best_complexity=best_complexity,
            mean_fitness=float(valid.mean()) if len(valid) else float("nan"),
            median_fitness=float(np.median(valid)) if len(valid) else float("nan"),
            n_invalid=int(len(fitnesses) - len(valid)),
            front_size=len(self.hall_of_fame.front()),
            n_evaluations=stats.n_evaluations - self._counted[0],
            n_cache_hits=stats.n_cache_hits - self._counted[1],
            seconds=time.perf_counter() - started,
            best_per_complexity={c: f for c, f, _ in entries},
        )
        if best_fitness > self.best_so_far:
            self.best_so_far, self.stagnant = best_fitness, 0
        else:
            self.stagnant += 1
        self.records.append(record)
        self._counted = (stats.n_evaluations, stats.n_cache_hits)
        if self.search.verbose:
            logger.info(
                "generation %d: best %.5g (complexity %s), front %d, %d evaluations, %.2f s",
                record.generation, record.best_fitness, record.best_complexity,
                record.front_size, record.n_evaluations, record.seconds,
            )
        return record

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint_due(self) -> bool:
        return self.search.checkpoint_path is not None and self.generation % self.search.checkpoint_every == 0

    def save_checkpoint(self, seconds_elapsed: float) -> None:
        state = {
            "format": CHECKPOINT_FORMAT,
            "generation": self.generation,
            "rng": generator_state(self.rng),
            "population": [
                {"trees": [str(tree) for tree in individual], "fitness": fitness_value(individual)}
                for individual in self.population
            ],
            "hall_of_fame": self.hall_of_fame.state(),
            "fitness_cache": self.fitness.cache.state_dict(),
            "fitness_stats": self.fitness.stats.as_dict(),
            "records": [_record_state(record) for record in self.records],
            "best_so_far": self.best_so_far,
            "stagnant": self.stagnant,
            "seconds_elapsed": seconds_elapsed,
        }
        write_json_atomically(self.search.checkpoint_path, state)

    def restore(self, state: Mapping[str, Any]) -> None:
        self.generation = int(state["generation"])
        self.rng = restore_generator(state["rng"])
        self.population = []
        for item in state["population"]:
            individual = PolicyIndividual(tree_from_prefix_string(text, self.primitive_set) for text in item["trees"])
            individual.fitness.values = (float(item["fitness"]),)
            self.population.append(individual)
        self.hall_of_fame = ParetoHallOfFame.from_state(state["hall_of_fame"], self.primitive_set)
        self.fitness.cache.load_state_dict(state["fitness_cache"])
        for name, value in state["fitness_stats"].items():
            if hasattr(self.fitness.stats, name) and not isinstance(getattr(type(self.fitness.stats), name, None), property):
                setattr(self.fitness.stats, name, type(getattr(self.fitness.stats, name))(value))
        self.records = [_record_from_state(item) for item in state["records"]]
        self.best_so_far = float(state["best_so_far"])
        self.stagnant = int(state["stagnant"])
        self.seconds_elapsed = float(state["seconds_elapsed"])
        self._counted = (self.fitness.stats.n_evaluations, self.fitness.stats.n_cache_hits)

    # ------------------------------------------------------------------ results
    def histories(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """One row per generation, and the best fitness per complexity per generation."""
        history = pd.DataFrame(
            [{key: value for key, value in vars(record).items() if key != "best_per_complexity"} for record in self.records]
        )
        front_history = pd.DataFrame(
            [
                {"generation": record.generation, "complexity": complexity, "best_fitness": fitness}
                for record in self.records
                for complexity, fitness in sorted(record.best_per_complexity.items())
            ]
        )
        return history, front_history

    def pareto_front(self) -> ParetoFront:
        """The hall of fame's front as deployable policies, with what scoring them meant."""
        normalization = normalization_for(self.model.state_names, self.normalization)
        policy_options = {
            "action_low": tuple(self.model.action_low),
            "action_high": tuple(self.model.action_high),
            "normalization": normalization,
            "history": self.history,
            "action_names": tuple(self.model.action_names),
        }
        entries = [
            FrontEntry(entry.complexity, entry.model_return,
                       Policy.from_tree(list(entry.trees), self.primitive_set, **policy_options), entry.trees)
            for entry in self.hall_of_fame.front()
        ]
        return ParetoFront(
            tuple(entries),
            benchmark=getattr(self.transitions, "benchmark", None),
            variables=tuple(self.model.state_names),
            actions=tuple(self.model.action_names),
            action_low=tuple(self.model.action_low),
            action_high=tuple(self.model.action_high),
            history=self.history,
            normalization=None if normalization is None else Normalization.from_dict(normalization),
            division_epsilon=self.primitive_set.division_epsilon,
            complexity_weights=self.weights.to_front_format(),
            fitness_info={
                "source": "model",
                "horizon": self.horizon,
                "gamma": self.gamma,
                "start_states": self.search.start_states,
                "n_start_states": self.search.n_start_states,
                "per_step": self.per_step,
            },
        )


def normalization_for(
    variables: Sequence[str], normalization: tuple[np.ndarray, np.ndarray] | None
) -> dict[str, dict[str, float]] | None:
    """``(mean, std)`` arrays as ``{"mean": {name: x}, "std": {...}}`` (the front format's)."""
    if normalization is None:
        return None
    mean, std = normalization
    return {
        "mean": {name: float(value) for name, value in zip(variables, mean)},
        "std": {name: float(value) for name, value in zip(variables, std)},
    }


def _record_state(record: GenerationRecord) -> dict[str, Any]:
    state = {key: value for key, value in vars(record).items() if key != "best_per_complexity"}
    state["best_per_complexity"] = [[c, f] for c, f in record.best_per_complexity.items()]
    return state


def _record_from_state(state: Mapping[str, Any]) -> GenerationRecord:
    values = dict(state)
    values["best_per_complexity"] = {c: f for c, f in values["best_per_complexity"]}
    return GenerationRecord(**values)


def _checked_operator(role: str, operator: Any) -> Any:
    if not callable(operator):
        raise TypeError(f"operator for role {role!r} must be callable, a class or a registered name, got {operator!r}.")
    return operator


def _check_operator_class(candidate: object) -> str | None:
    if not isinstance(candidate, type) or not callable(getattr(candidate, "__call__", None)):
        return f"expected an operator class, got {candidate!r}"
    return None


def _primitive_set(choice: Any, variables: Sequence[str]) -> PolicyPrimitiveSet:
    if choice == "default":
        return default_primitive_set(variables)
    if isinstance(choice, str):
        factory = plugins.load("gprl.primitives", choice, check=lambda f: None if callable(f) else "not callable")
        return factory(variables)
    if callable(choice):
        return choice(variables)
    raise TypeError(f"primitives must be 'default', a registered name or a factory, got {choice!r}.")


def _benchmark_of(transitions: Any) -> Any:
    """The registry entry of the data's benchmark, or None for data that names none."""
    from gprl.envs.registry import get_benchmark

    name = getattr(transitions, "benchmark", None)
    return None if name is None else get_benchmark(name)


def _physics_for(benchmark: Any, transitions: Any) -> Any:
    """The benchmark's pure physics where it has one (start states and the return's T and γ)."""
    if benchmark is None or benchmark.physics is None:
        return None
    return benchmark.make_physics(**(getattr(transitions, "env_kwargs", None) or {}))


def _return_settings(search: GPRL, benchmark: Any, physics: Any, history: int) -> tuple[int, float, bool]:
    """T, γ and per-step from the search's settings, else the physics', else the registry's.

    Data that name no benchmark (a user's plant) need ``horizon`` and ``gamma`` (or
    ``quality``) explicitly: there is no silent default.
    """
    horizon = search.horizon or getattr(physics, "horizon", None)
    if horizon is None:
        if benchmark is None:
            raise ValueError(
                "the data name no benchmark, so the rollout length is unknown: pass horizon=... "
                "(the paper's T) to GPRL, or --horizon on the command line."
            )
        horizon = benchmark.checked_horizon()
    if search.gamma is not None or search.quality is not None:
        gamma = search.gamma if search.gamma is not None else search.quality ** (1.0 / (horizon - 1))
    elif physics is not None:
        gamma = physics.gamma
    elif benchmark is None:
        raise ValueError(
            "the data name no benchmark, so the discount is unknown: pass gamma=... (or quality=...) "
            "to GPRL, or --gamma on the command line."
        )
    else:
        gamma = benchmark.checked_gamma()
    if search.per_step is not None:
        per_step = search.per_step
    else:
        per_step = benchmark.per_step if benchmark is not None else history > 0
    return int(horizon), float(gamma), bool(per_step)


def _progress_bar(enabled: bool, total: int, initial: int) -> Any:
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc="generations", unit="gen", dynamic_ncols=True)
