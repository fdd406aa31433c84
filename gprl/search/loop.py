"""The generation loop of one search: its mutable state, the generations, checkpoints and the front.

Each generation builds a new population from the last one in the paper's order and ratios
(Hein, Udluft & Runkler 2018, §3 and its GA listing): subtree crossover of tournament
winners (0.45), reproduction of tournament winners (0.05), automatic cancellation of the
best individuals (0.1), Gaussian terminal mutation of the best per complexity as local
search (0.1, N·r_a copies each) and new random individuals (0.3). Every new policy is scored by its model
return; the whole population is rolled out at once. A Pareto hall of fame keeps the best
policy of every complexity level. The operators are called only through their roles'
protocols (:mod:`gprl.gp.roles`), so any plugged-in operator gets exactly the same calls.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from gprl.atomic import write_json_atomically
from gprl.data.start_states import sample_start_states
from gprl.distributed import resolve_backend
from gprl.front import ParetoFront
from gprl.gp.cache_key import SimplifiedKey
from gprl.gp.complexity import ComplexityWeights, TreeLimits, individual_complexity
from gprl.gp.elite import best_individuals, best_per_complexity
from gprl.gp.hall_of_fame import ParetoHallOfFame
from gprl.gp.individual import PolicyIndividual, fitness_value, tree_from_prefix_string
from gprl.gp.operators import NewRandom
from gprl.search.checkpoint import (
    CHECKPOINT_FORMAT,
    cache_file_of,
    cache_file_state,
    check_checkpoint,
    checksum,
    generator_state,
    read_cache_entries,
    restore_generator,
    search_parameters,
)
from gprl.search.fitness import ModelReturn
from gprl.search.front_building import search_front
from gprl.search.input_normalization import resolve_normalization
from gprl.search.inputs import policy_inputs, policy_variables
from gprl.progress import ProgressBar
from gprl.search.operator_set import ConstructorArguments, build_operators
from gprl.search.problem import benchmark_of, physics_for, primitive_set_for, return_settings
from gprl.search.records import GenerationRecord, histories, record_from_state, record_state

if TYPE_CHECKING:
    from gprl.search.estimator import GPRL

logger = logging.getLogger(__name__)

__all__ = ["SearchRun", "normalization_for", "operator_counts"]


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


class SearchRun:
    """The mutable state of one search; ``GPRL`` itself only holds parameters."""

    def __init__(self, search: GPRL, model: Any, transitions: Any, physics: Any) -> None:
        self.search = search
        self.model = model
        self.transitions = transitions
        self.benchmark = benchmark_of(transitions)
        self.physics = physics if physics is not None else physics_for(self.benchmark, transitions)
        self.history = int(getattr(model, "history", 0) or 0)
        self.n_actions = len(model.action_names)
        self.variables = policy_variables(model.state_names, self.history)
        self.primitive_set = primitive_set_for(search.primitives, self.variables)
        self.horizon, self.gamma, self.per_step = return_settings(search, self.benchmark, self.physics, self.history)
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
        self.normalization = resolve_normalization(search.normalize_inputs, state_names=model.state_names,
                                                   history=self.history, transitions=transitions,
                                                   benchmark=self.benchmark)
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
        self._set_up_search()
        self._attach_backend()

    def _attach_backend(self) -> None:
        """Hand the fitness's rollouts to the search's backend (none: this process)."""
        backend = resolve_backend(self.search.backend)
        self._own_backend = backend is not None and backend is not self.search.backend  # made from a name here
        self._backend = backend
        if backend is not None:
            self.fitness.executor = backend.executor_for(self.fitness)

    def close(self) -> None:
        """Release the backend's workers (and a Ray instance started for this search)."""
        executor = getattr(self.fitness, "executor", None)
        if executor is not None:
            executor.close()
            self.fitness.executor = None
        if getattr(self, "_own_backend", False):
            self._backend.close()

    def _set_up_search(self) -> None:
        """What every search has, whatever it scores: needs ``search``, ``primitive_set``,
        ``n_actions``, ``rng`` and ``fitness`` (a callable on individuals with ``stats``,
        ``cache`` and ``invalid_fitness``, as :class:`ModelReturn`)."""
        search = self.search
        weights = ComplexityWeights.for_primitive_set(self.primitive_set)
        self.weights = weights.updated(search.complexity_weights) if search.complexity_weights else weights
        self.limits = TreeLimits(search.max_depth, search.max_nodes, search.max_complexity)
        self.operators = build_operators(search.operators, self._constructor_arguments())
        self.new_random = NewRandom(self.operators.init)
        self.hall_of_fame = ParetoHallOfFame(self.weights, primitive_set=self.primitive_set)
        self.population: list[PolicyIndividual] = []
        self.generation = 0
        self.records: list[GenerationRecord] = []
        self.best_so_far = -math.inf
        self.stagnant = 0
        self.seconds_elapsed = 0.0
        self._counted = (0, 0)  # evaluations and cache hits already attributed to a generation

    # ------------------------------------------------------------------ set-up
    def _constructor_arguments(self) -> ConstructorArguments:
        """What every class of each role is built with (documented on the role's protocol)."""
        search = self.search
        return {
            "init": (
                (search.min_depth, search.max_depth, search.max_nodes, search.max_complexity),
                {"complexity_weights": self.weights,
                 # only when set, so an init class of a plugin need not know the keyword
                 **({} if search.constant_probability is None else {"constant_probability": search.constant_probability})},
            ),
            "selection": ((search.tournament_size,), {}),
            "crossover": ((self.limits,), {"complexity_weights": self.weights}),
            "reproduction": ((), {}),
            "cancellation": (
                (self.primitive_set, self._check_inputs()),
                {"complexity_weights": self.weights, "limits": self.limits},
            ),
            "mutation": ((search.mutation_copies(),), {}),
        }

    def _check_inputs(self) -> np.ndarray:
        """Inputs that auto-cancellation must keep the actions unchanged on: start and data states."""
        data_rows = np.random.default_rng(0).choice(len(self.transitions), size=min(500, len(self.transitions)), replace=False)
        pool = self.transitions.history_windows(self.history) if self.history else self.transitions.states
        observations = np.concatenate([self.start_states[:500], pool[data_rows]])
        return policy_inputs(observations, self.normalization)

    def initialise(self, population: Sequence[PolicyIndividual] | None = None) -> None:
        """Draw (or take copies of ``population``) and score the first population (generation 0)."""
        started = time.perf_counter()
        if population is not None:
            self.population = [individual.copy(keep_fitness=False) for individual in population]
        else:
            self.population = [self.new_random(self.primitive_set, self.rng, self.n_actions)
                               for _ in range(self.search.population_size)]
        self._evaluate(self.population)
        self._finish_generation(started)

    # ------------------------------------------------------------------ the loop
    def evolve(self) -> None:
        """Run generations until ``n_generations``, a stopping rule or a callback ends the run."""
        search = self.search
        bar = ProgressBar(search.progress, total=search.n_generations, description="generations", unit="gen",
                          initial=self.generation)
        # max_seconds budgets this call (a resumed run gets it afresh); the checkpoint's
        # seconds_elapsed keeps the run's total across resumes.
        call_started = time.perf_counter()
        wall_started = call_started - self.seconds_elapsed
        try:
            while self.generation < search.n_generations:
                if search.max_seconds is not None and time.perf_counter() - call_started >= search.max_seconds:
                    logger.info("stopping: wall time %.0f s reached", search.max_seconds)
                    break
                if search.stagnation_generations is not None and self.stagnant >= search.stagnation_generations:
                    logger.info("stopping: no improvement for %d generations", self.stagnant)
                    break
                record = self.next_generation()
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
            bar.close()
        if search.checkpoint_path is not None:
            self.save_checkpoint(time.perf_counter() - wall_started)

    def next_generation(self) -> GenerationRecord:
        """Breed, score and record one generation (no stopping rule, checkpoint or callback)."""
        started = time.perf_counter()
        self.population = self._next_population()
        self.generation += 1
        return self._finish_generation(started)

    def _next_population(self) -> list[PolicyIndividual]:
        """One generation in the paper's order: crossover, reproduction, cancellation, mutation, new."""
        counts = operator_counts(self.search.population_size, self.search.rates())
        operators, rng = self.operators, self.rng
        select = operators.selection
        offspring: list[PolicyIndividual] = []
        parents = select(self.population, counts["crossover"], rng)
        for first, second in zip(parents[0::2], parents[1::2]):
            offspring.extend(operators.crossover(first, second, rng))
        offspring.extend(operators.reproduction(winner, rng) for winner in select(self.population, counts["reproduction"], rng))
        cancel, originals = self._local_search_choice(counts)
        offspring.extend(operators.cancellation(individual, rng) for individual in cancel)
        proposals = [operators.mutation(original, rng) for original in originals]
        fresh = [self.new_random(self.primitive_set, rng, self.n_actions) for _ in range(counts["new_random"])]
        # Offspring that kept a fitness (cancelled copies, whose actions provably did not change;
        # reproduced ones) are candidates at their own, possibly lower, complexity too. The
        # evaluated ones are offered by _evaluate; mutation survivors are copies of candidates.
        kept = [individual for individual in offspring if individual.fitness.valid]
        # One batched evaluation for everything new, mutation proposals included.
        copies, must_beat, copy_complexities = self._proposal_targets(originals, proposals)
        self._evaluate(offspring + fresh + copies, must_beat=[-math.inf] * (len(offspring) + len(fresh)) + must_beat,
                       complexities=[None] * (len(offspring) + len(fresh)) + copy_complexities)
        self._offer(kept)
        improved = [
            operators.mutation.select_improvement(original, [copy for copy in batch if copy.fitness.valid]).copy()
            for original, batch in zip(originals, proposals)
        ]
        return offspring + improved + fresh

    def _proposal_targets(self, originals: Sequence[PolicyIndividual], proposals: Sequence[Sequence[PolicyIndividual]],
                          ) -> tuple[list[PolicyIndividual], list[float], list[float]]:
        """The mutation copies, the fitness each must beat to matter, and their complexities.

        A copy replaces its original only if strictly fitter (GA listing, step 3(c.vi)), so a
        copy of the original's complexity that provably cannot beat it is dropped unfinished
        (:mod:`gprl.search.rollout`): the hall of fame already holds at least the original's
        fitness at that complexity, so neither the population nor the front can change.
        """
        copies, must_beat, complexities = [], [], []
        # A node's weight follows from its name, so copies of one shape (most are: terminal
        # mutation changes constants) share their complexity; ten thousand copies, ~a hundred shapes.
        by_shape: dict[tuple[str, ...], float] = {}
        for original, batch in zip(originals, proposals):
            level = individual_complexity(original, self.weights)
            for copy in batch:
                shape = tuple([node.name for tree in copy for node in tree])
                complexity = by_shape.get(shape)
                if complexity is None:
                    complexity = by_shape[shape] = individual_complexity(copy, self.weights)
                copies.append(copy)
                complexities.append(complexity)
                must_beat.append(fitness_value(original) if complexity == level else -math.inf)
        return copies, must_beat, complexities

    def _local_search_choice(self, counts: Mapping[str, int]) -> tuple[list[PolicyIndividual], list[PolicyIndividual]]:
        """Whom auto-cancellation and terminal mutation work on (``GPRL(local_search=...)``).

        ``"best"`` (the paper): the N·r_a best of the generation are cancelled and the N·r_m
        best per complexity level mutated (:mod:`gprl.gp.elite`); ``"tournament"``: the
        winners of tournaments, drawn for cancellation first.
        """
        if self.search.local_search == "tournament":
            select = self.operators.selection
            cancel = select(self.population, counts["cancellation"], self.rng)
            return cancel, select(self.population, counts["mutation"], self.rng)
        complexities = [individual_complexity(individual, self.weights) for individual in self.population]
        return (best_individuals(self.population, counts["cancellation"]),
                best_per_complexity(self.population, complexities, counts["mutation"]))

    def _evaluate(self, individuals: Sequence[PolicyIndividual], *, must_beat: Sequence[float] | None = None,
                  complexities: Sequence[float | None] | None = None) -> None:
        """Score the unevaluated ``individuals`` and offer them to the hall of fame.

        ``must_beat`` and known ``complexities`` (None where unknown) are per individual;
        a proposal pruned against its ``must_beat`` stays unevaluated and is not offered.
        """
        positions = [position for position, individual in enumerate(individuals) if not individual.fitness.valid]
        if not positions:
            return
        pending = [individuals[position] for position in positions]
        values = self.fitness(pending, must_beat=None if must_beat is None else [must_beat[p] for p in positions])
        scored = [index for index, value in enumerate(values) if not math.isnan(value)]
        for index in scored:
            pending[index].fitness.values = (float(values[index]),)
        known = [None] * len(positions) if complexities is None else [complexities[p] for p in positions]
        self._offer([pending[index] for index in scored], [known[index] for index in scored])

    def _offer(self, individuals: Sequence[PolicyIndividual], complexities: Sequence[float | None] | None = None) -> None:
        known = complexities or [None] * len(individuals)
        levels = [individual_complexity(individual, self.weights) if complexity is None else complexity
                  for individual, complexity in zip(individuals, known)]
        self.hall_of_fame.update(individuals, levels)

    def _finish_generation(self, started: float) -> GenerationRecord:
        stats = self.fitness.stats
        fitnesses = np.array([fitness_value(individual) for individual in self.population])
        valid = fitnesses[fitnesses > self.fitness.invalid_fitness]
        if self.generation == 0 and len(fitnesses) and not len(valid):
            raise ValueError(
                f"every one of the {len(fitnesses)} policies of the first population produced NaN or infinity on the "
                "world model, so there is nothing to search: the model is broken (NaN weights, or data scaled "
                "beyond float32); refit it, and check its errors with gprl fit.")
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

    def checkpoint_parameters(self) -> dict[str, Any]:
        """The settings a checkpoint records and a resume must match (as JSON values)."""
        return search_parameters(self.search.get_params())

    def save_checkpoint(self, seconds_elapsed: float) -> None:
        """Write everything a resumed run needs to continue as if never stopped, with the
        parameters it was made with and a checksum (checked by :meth:`restore`)."""
        parameters = self.checkpoint_parameters()
        cache = self.fitness.cache.state_dict()
        # The cache first: a run killed between the two writes leaves a cache of a newer
        # generation than its checkpoint, which the resume recognises and does without.
        write_json_atomically(cache_file_of(self.search.checkpoint_path),
                              cache_file_state(cache["entries"], generation=self.generation, parameters=parameters))
        state = {
            "search_parameters": parameters,
            "format": CHECKPOINT_FORMAT,
            "generation": self.generation,
            "rng": generator_state(self.rng),
            "population": [
                {"trees": [str(tree) for tree in individual], "fitness": fitness_value(individual)}
                for individual in self.population
            ],
            "hall_of_fame": self.hall_of_fame.state(),
            "fitness_cache": {**cache, "entries": []},  # in the file beside it (see gprl.search.checkpoint)
            "fitness_stats": self.fitness.stats.as_dict(),
            "records": [record_state(record) for record in self.records],
            "best_so_far": self.best_so_far,
            "stagnant": self.stagnant,
            "seconds_elapsed": seconds_elapsed,
        }
        state["checksum"] = checksum(state)
        write_json_atomically(self.search.checkpoint_path, state)

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from a state written by :meth:`save_checkpoint` (instead of :meth:`initialise`).

        Raises:
            ValueError: the checkpoint was edited or damaged, is of a search with other
                parameters, or caches a fitness the task cannot give.
        """
        path = str(self.search.checkpoint_path)
        check_checkpoint(state, self.checkpoint_parameters(), path,
                         max_fitness=getattr(self.fitness, "max_fitness", lambda: None)())
        population = state.get("population")
        if not isinstance(population, list) or len(population) != self.search.population_size:
            size = len(population) if isinstance(population, list) else type(population).__name__
            raise ValueError(f"checkpoint {path} holds a population of {size}, not {self.search.population_size}; "
                             "delete it to start afresh.")
        try:
            self._restore_state(state)
        except (LookupError, TypeError, ValueError, AttributeError, OverflowError) as error:
            raise ValueError(f"checkpoint {path} is not a complete gprl checkpoint ({type(error).__name__}: "
                             f"{str(error)[:160]}); delete it to start afresh.") from None

    def _restore_state(self, state: Mapping[str, Any]) -> None:
        self.generation = int(state["generation"])
        self.rng = restore_generator(state["rng"])
        self.population = []
        for item in state["population"]:
            individual = PolicyIndividual(tree_from_prefix_string(text, self.primitive_set) for text in item["trees"])
            individual.fitness.values = (float(item["fitness"]),)
            self.population.append(individual)
        self.hall_of_fame = ParetoHallOfFame.from_state(state["hall_of_fame"], self.primitive_set)
        self.fitness.cache.load_state_dict(state["fitness_cache"])
        if not state["fitness_cache"]["entries"]:  # checkpoints before the cache file held it inline
            self._restore_cache_file(state)
        for name, value in state["fitness_stats"].items():
            if hasattr(self.fitness.stats, name) and not isinstance(getattr(type(self.fitness.stats), name, None), property):
                setattr(self.fitness.stats, name, type(getattr(self.fitness.stats, name))(value))
        self.records = [record_from_state(item) for item in state["records"]]
        self.best_so_far = float(state["best_so_far"])
        self.stagnant = int(state["stagnant"])
        self.seconds_elapsed = float(state["seconds_elapsed"])
        self._counted = (self.fitness.stats.n_evaluations, self.fitness.stats.n_cache_hits)

    def _restore_cache_file(self, state: Mapping[str, Any]) -> None:
        entries, problem = read_cache_entries(
            self.search.checkpoint_path, generation=self.generation, parameters=state["search_parameters"],
            max_fitness=getattr(self.fitness, "max_fitness", lambda: None)())
        if problem is not None:
            warnings.warn(f"the fitness cache {problem}; the run resumes without it, rolling out again the "
                          "policies it held as they come back (same returns up to float rounding).", stacklevel=4)
        self.fitness.cache.load_state_dict({**state["fitness_cache"], "entries": entries})

    # ------------------------------------------------------------------ results
    def histories(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """One row per generation, and the best fitness per complexity per generation."""
        return histories(self.records)

    def pareto_front(self) -> ParetoFront:
        """The hall of fame's front as deployable policies, with what scoring them meant."""
        return search_front(self)
