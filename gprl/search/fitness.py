"""Model-based return: roll whole populations of policies out in a world model at once.

The fitness of a policy is the mean, over a fixed set of start states, of its discounted
return ``sum_k gamma**k r_k`` over ``horizon`` steps in a world model. Every individual sees
the same start states, so fitnesses are comparable within and across generations.

Speed comes from batching everything: a whole group of individuals advances from all
start states in one world-model call per time step (:mod:`gprl.search.rollout`), and a
fitness cache keyed by the simplified expression skips individuals seen before. This module
is the fitness function's face: it checks its inputs, answers from the cache, hands the
rest to :class:`~gprl.search.rollout.PopulationRollout` and averages the returns.

Policies that produce NaN or infinity (in an action, or through the model's response)
get ``invalid_fitness``, a large negative but *finite* number, so that selection and
statistics keep working; they are counted in ``stats.n_nonfinite``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from gprl.gp.cache_key import SimplifiedKey
from gprl.search.cache import FitnessCache
from gprl.search.inputs import InputColumns
from gprl.search.interpreter import PrimitiveSetLike
from gprl.search.rollout import ActionSource, PopulationRollout, Pruning

logger = logging.getLogger(__name__)

INVALID_FITNESS = -1.0e9
"""Fitness of a policy whose rollout produced NaN or infinity: far below any real return
(the worst CPB return is -31.75, the worst IB cost per step a few hundred) yet finite."""


@dataclass
class FitnessStats:
    """Running counters of a :class:`ModelReturn` (all calls together)."""

    n_calls: int = 0
    n_individuals: int = 0  # individuals asked for
    n_evaluations: int = 0  # distinct individuals actually rolled out
    n_cache_hits: int = 0
    n_duplicates: int = 0  # repeats within one call, evaluated once
    n_nonfinite: int = 0  # rollouts given invalid_fitness
    n_pruned: int = 0  # proposals stopped once they provably could not beat their target
    n_rows_stepped: int = 0  # (individual, start state) rows advanced by a model step
    n_twin_rows: int = 0  # of those, rows that took a twin's result (same state and action) instead of a model row
    n_model_calls: int = 0
    n_offloaded: int = 0  # distinct individuals rolled out by a backend's workers (gprl.distributed)
    seconds: float = 0.0
    seconds_keys: float = 0.0  # cache keys (simplification)
    seconds_compile: float = 0.0
    seconds_interpreter: float = 0.0
    seconds_model: float = 0.0

    @property
    def seconds_bookkeeping(self) -> float:
        """Everything else: input building, compaction, reward accumulation."""
        return self.seconds - self.seconds_keys - self.seconds_compile - self.seconds_interpreter - self.seconds_model

    def as_dict(self) -> dict[str, float]:
        """Counters as a flat dict (for logs and JSON lines)."""
        return {**asdict(self), "seconds_bookkeeping": self.seconds_bookkeeping}


#: the counters a share of a generation adds wherever it is rolled out (times stay local)
SHARE_COUNTERS = ("n_evaluations", "n_nonfinite", "n_pruned", "n_rows_stepped", "n_model_calls")


def _as_tree_list(individual: Any) -> list[Any]:
    """An individual is a list of trees; a bare tree (a list of nodes) is a 1-action policy."""
    if len(individual) and hasattr(individual[0], "arity"):
        return [individual]
    return list(individual)


class ModelReturn:
    """Fitness function: mean discounted model return of each individual.

    Args:
        model: a ``WorldModel``; its ``device`` hosts the rollouts.
        start_states: ``(n_start_states, n_states)``, or ``(n, history, n_states)`` windows
            for a history model (see :func:`gprl.data.sample_start_states`).
        primitive_set: supplies ``primitives[name].torch`` for every node name.
        horizon: the paper's T.
        gamma: discount; give it or ``quality``, not both.
        quality: sets ``gamma = quality ** (1 / (horizon - 1))``, the weight left on the last step.
        per_step: divide the return by ``horizon`` (the IB reports mean cost per step).
        normalization: ``(mean, std)`` per model state variable; policy inputs are then
            ``(x - mean) / std`` (the world model's training statistics).
        input_names: policy variable names in column order; each is a model state name
            (lag 0) or ``"<state>_<lag>"`` for history models. Defaults to
            ``primitive_set.variable_names``.
        chunk_rows: most rows per ``model.step`` call (bounds memory).
        max_rollout_rows: individuals are rolled out in groups of at most this many
            (individual, start state) rows.
        compact: stop stepping a rollout once the model calls it terminal; its last reward
            repeats to the horizon. This is also what makes terminal states absorbing for
            models that do not freeze them (``MLPWorldModel``). ``False`` steps every row
            for the whole horizon and takes the model's rewards as they come: a reference
            for models that freeze terminal states themselves.
        skip_absorbed_starts: score start states that are already absorbing (e.g. CPB
            data states that have failed) as ``reward(state)`` on every step, without
            rolling them out: they cost nothing and cannot be steered back by a model
            error. Needs the model's task layer, an object with ``terminal(states)`` and
            ``reward(states)`` found as ``model.physics_`` or ``model.physics``; Markov
            models only. Without one every start state is rolled out.
        cache: ``True`` for a fresh :class:`FitnessCache`, a cache to share, or ``False``.
        cache_key: maps an individual's list of trees to its cache key (default
            :class:`~gprl.gp.cache_key.SimplifiedKey`: the simplified expression, so ``add(x, 0)`` and
            ``x`` share an entry).
        invalid_fitness: fitness of a policy whose rollout produced NaN or infinity.
        dtype: float32 (fast) or float64.
    """

    def __init__(
        self,
        model: Any,
        start_states: np.ndarray | torch.Tensor,
        *,
        primitive_set: PrimitiveSetLike,
        horizon: int,
        gamma: float | None = None,
        quality: float | None = None,
        per_step: bool = False,
        normalization: tuple[Sequence[float], Sequence[float]] | None = None,
        input_names: Sequence[str] | None = None,
        chunk_rows: int = 2**20,
        max_rollout_rows: int = 2**20,
        compact: bool = True,
        skip_absorbed_starts: bool = True,
        cache: FitnessCache | bool = True,
        cache_key: Callable[[Sequence[Any]], Hashable] | None = None,
        invalid_fitness: float = INVALID_FITNESS,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}.")
        # What a replica in another process is built from (see replica_arguments); no cache.
        self._arguments = {
            "primitive_set": primitive_set, "horizon": horizon, "gamma": gamma, "quality": quality,
            "per_step": per_step, "normalization": normalization, "input_names": input_names,
            "chunk_rows": chunk_rows, "max_rollout_rows": max_rollout_rows, "compact": compact,
            "skip_absorbed_starts": skip_absorbed_starts, "cache": False, "cache_key": cache_key,
            "invalid_fitness": invalid_fitness, "dtype": dtype,
        }
        #: where distinct individuals are rolled out: None in this process, or an object with
        #: ``takes(n_policies, n_live_starts)`` and ``evaluate(policies, targets, n_live_starts)``
        #: that returns their fitness and the counters it added (:mod:`gprl.distributed`).
        self.executor: Any = None
        self.model = model
        self.horizon = horizon
        self.gamma = _discount(gamma, quality, horizon)
        self.per_step = per_step
        self.chunk_rows = _positive_int("chunk_rows", chunk_rows)
        self.max_rollout_rows = _positive_int("max_rollout_rows", max_rollout_rows)
        self.compact = compact
        self.invalid_fitness = float(invalid_fitness)
        self.dtype = dtype
        self.device = torch.device(getattr(model, "device", "cpu"))
        self.history = int(getattr(model, "history", 0) or 0)
        self.state_names = tuple(model.state_names)
        self.n_actions = len(model.action_names)
        self.cache = FitnessCache() if cache is True else (cache or None)
        self.cache_key = cache_key or SimplifiedKey(primitive_set)
        self.stats = FitnessStats()

        self.start_states = self._check_start_states(start_states)
        self._split_absorbed_starts(skip_absorbed_starts)
        rollout_states = getattr(model, "rollout_states", None)
        if rollout_states is not None:  # a model that carries more than the window (WorldModel's docs)
            self.live_start_states = rollout_states(self.live_start_states).to(device=self.device, dtype=self.dtype)
        names = tuple(primitive_set.variable_names) if input_names is None else tuple(input_names)
        inputs = InputColumns(
            primitive_set, names, state_names=self.state_names, history=self.history,
            normalization=normalization, dtype=dtype, device=self.device,
        )
        task = task_layer(model)
        self.max_reward = getattr(task, "max_reward", None) if task is not None else None
        self._rollouts = PopulationRollout(
            model, self.live_start_states, inputs, horizon=horizon, gamma=self.gamma,
            chunk_rows=self.chunk_rows, compact=compact, dtype=dtype, device=self.device, stats=self.stats,
            max_reward=self.max_reward,
        )

    def max_fitness(self) -> float | None:
        """The highest fitness any policy can have (every step at the task's ``max_reward``),
        or None where the task does not bound its rewards: a checkpoint's cache is held to it."""
        if self.max_reward is None:
            return None
        best = float(self.max_reward) * float(np.sum(self.gamma ** np.arange(self.horizon, dtype=np.float64)))
        return best / self.horizon if self.per_step else best

    def replica_arguments(self) -> tuple[Any, torch.Tensor, dict[str, Any]]:
        """``(model, start_states, keyword arguments)`` that build an equal ``ModelReturn``
        without a cache: what a worker process holds to roll out a share of a generation.
        ``ModelReturn(model, start_states, **arguments)._evaluate`` then gives the same
        fitness values for the same policies, whatever share of them it gets."""
        return self.model, self.start_states, dict(self._arguments)

    # ----------------------------------------------------------------- validation
    def _check_start_states(self, start_states: np.ndarray | torch.Tensor) -> torch.Tensor:
        states = torch.as_tensor(np.asarray(start_states, dtype=np.float64)) if not isinstance(
            start_states, torch.Tensor
        ) else start_states.detach()
        n_states = len(self.state_names)
        expected = (n_states,) if self.history == 0 else (self.history, n_states)
        if states.dim() != 1 + len(expected) or tuple(states.shape[1:]) != expected or len(states) == 0:
            raise ValueError(
                f"start_states must have shape (n_start_states, {', '.join(map(str, expected))}) for this "
                f"{'history' if self.history else 'Markov'} model, got {tuple(states.shape)}; "
                "build them with gprl.data.sample_start_states(...)."
            )
        if not torch.isfinite(states).all():
            raise ValueError("start_states contain NaN or infinity; drop those rows.")
        # A copy: the caller's array must not change, whatever the rollouts do.
        return states.to(device=self.device, dtype=self.dtype, copy=True).contiguous()

    def _split_absorbed_starts(self, enabled: bool) -> None:
        """Set ``live_start_states`` and the constant return of the absorbed ones."""
        task = task_layer(self.model) if enabled and self.history == 0 else None
        absorbed = np.zeros(len(self.start_states), dtype=bool)
        self._absorbed_return = 0.0  # summed over the absorbed start states
        if task is not None:
            states = self.start_states.to(torch.float64).cpu().numpy()
            absorbed = np.asarray(task.terminal(states), dtype=bool).reshape(-1)
            rewards = np.asarray(task.reward(states), dtype=np.float64).reshape(-1)[absorbed]
            discount_sum = float(np.sum(self.gamma ** np.arange(self.horizon, dtype=np.float64)))
            self._absorbed_return = float(rewards.sum()) * discount_sum
        self.n_absorbed_starts = int(absorbed.sum())
        self.live_start_states = self.start_states[torch.as_tensor(~absorbed, device=self.device)]

    # ----------------------------------------------------------------- public API
    @property
    def n_nonfinite(self) -> int:
        """How many rollouts produced NaN or infinity and scored ``invalid_fitness``."""
        return self.stats.n_nonfinite

    def __call__(self, individuals: Sequence[Any], *, must_beat: Sequence[float] | None = None) -> np.ndarray:
        """Return the fitness of every individual (a list of trees, one per action).

        Args:
            must_beat: per individual, a fitness it only matters above, or ``-inf``. An
                individual with a finite one is a local-search proposal: it skips the cache
                (its freshly drawn constants are never seen twice) and, where the task bounds
                its rewards (``max_reward`` of the model's task layer), its rollout stops
                once its fitness provably cannot exceed the target; it then gets NaN. Every
                fitness that is reported is exactly the one computed without ``must_beat``.
        """
        started = time.perf_counter()
        policies = [self._check_individual(individual, position) for position, individual in enumerate(individuals)]
        targets = np.full(len(policies), -np.inf) if must_beat is None else np.asarray(must_beat, dtype=np.float64)
        if targets.shape != (len(policies),):
            raise ValueError(f"must_beat needs one value per individual ({len(policies)}), got shape {targets.shape}.")
        proposals = np.isfinite(targets)
        keys_started = time.perf_counter()
        keys = [None if proposal else self.cache_key(trees) for trees, proposal in zip(policies, proposals)]
        self.stats.seconds_keys += time.perf_counter() - keys_started

        fitness = np.empty(len(policies), dtype=np.float64)
        pending: dict[Hashable, list[int]] = {}
        for position, key in enumerate(keys):
            if key is None:
                pending[("proposal", position)] = [position]
                continue
            if key in pending:
                pending[key].append(position)
                self.stats.n_duplicates += 1
                continue
            cached = self.cache.get(key) if self.cache is not None else None
            if cached is not None:
                fitness[position] = cached
                self.stats.n_cache_hits += 1
            else:
                pending[key] = [position]
        if pending:
            unique = [policies[positions[0]] for positions in pending.values()]
            values = self._evaluate(unique, np.array([targets[positions].min() for positions in pending.values()]))
            for (key, positions), value in zip(pending.items(), values):
                fitness[positions] = value
                if self.cache is not None and keys[positions[0]] is not None:
                    self.cache.put(key, float(value))
        self.stats.n_calls += 1
        self.stats.n_individuals += len(policies)
        self.stats.seconds += time.perf_counter() - started
        logger.debug(
            "model return of %d individuals: %d rolled out, %.2f s", len(policies), len(pending),
            time.perf_counter() - started,
        )
        return fitness

    def evaluate_batch(self, population: ActionSource, n_policies: int) -> np.ndarray:
        """Fitness of ``n_policies`` policies given in batch form (no cache, no pruning).

        ``population`` maps the policy inputs of every rollout row to actions like a compiled
        population (:class:`~gprl.search.rollout.ActionSource`), e.g. a batch of neural-network
        policies: they are scored on exactly the start states, horizon, discount and inputs
        the equations are scored on. Rollouts that produce NaN or infinity get ``invalid_fitness``.
        """
        started = time.perf_counter()
        if len(self.live_start_states) == 0:
            fitness = np.full(n_policies, self._mean_return(np.zeros(n_policies)))
        else:
            group = max(1, self.max_rollout_rows // len(self.live_start_states))
            parts = [self._rollouts.run_compiled(population.subset(np.arange(start, min(start + group, n_policies)))
                                                 if n_policies > group else population,
                                                 min(group, n_policies - start))
                     for start in range(0, n_policies, group)]
            live_sums, invalid = np.concatenate([part[0] for part in parts]), np.concatenate([part[1] for part in parts])
            fitness = self._mean_return(live_sums)
            bad = invalid | ~np.isfinite(fitness)
            fitness[bad] = self.invalid_fitness
            self.stats.n_nonfinite += int(bad.sum())
        self.stats.n_calls += 1
        self.stats.n_individuals += n_policies
        self.stats.n_evaluations += n_policies
        self.stats.seconds += time.perf_counter() - started
        return fitness

    def evaluate_share(self, policies: list[list[Any]], targets: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
        """Fitness of distinct policies (lists of trees), here, without the cache: a worker's
        share of a generation. ``targets`` are as ``must_beat`` (``-inf``: never pruned).
        Returns the fitness (NaN where pruned) and the counters this added (:data:`SHARE_COUNTERS`)."""
        before = {name: getattr(self.stats, name) for name in SHARE_COUNTERS}
        executor, self.executor = self.executor, None
        try:
            fitness = self._evaluate(policies, np.asarray(targets, dtype=np.float64))
        finally:
            self.executor = executor
        return fitness, {name: getattr(self.stats, name) - before[name] for name in SHARE_COUNTERS}

    def _check_individual(self, individual: Any, position: int) -> list[Any]:
        trees = _as_tree_list(individual)
        if len(trees) != self.n_actions:
            raise ValueError(
                f"individual {position} has {len(trees)} trees but the model has {self.n_actions} "
                f"actions ({', '.join(self.model.action_names)}); give one tree per action."
            )
        return trees

    def _evaluate(self, policies: list[list[Any]], targets: np.ndarray) -> np.ndarray:
        """Roll out distinct policies, in groups that fit ``max_rollout_rows``."""
        n_live = len(self.live_start_states)
        if n_live == 0:  # every start state is absorbing: nothing a policy does matters
            self.stats.n_evaluations += len(policies)
            return np.full(len(policies), self._mean_return(np.zeros(len(policies))))
        if self.executor is not None and self.executor.takes(len(policies), n_live):
            fitness, counts = self.executor.evaluate(policies, targets, n_live)
            self.stats.n_offloaded += len(policies)
            for name, value in counts.items():
                setattr(self.stats, name, getattr(self.stats, name) + value)
            return fitness
        group = max(1, self.max_rollout_rows // n_live)
        returns = [self._score(policies[start : start + group], targets[start : start + group])
                   for start in range(0, len(policies), group)]
        return np.concatenate(returns)

    def _score(self, policies: list[list[Any]], targets: np.ndarray) -> np.ndarray:
        """Fitness of one rollout group; ``invalid_fitness`` where a rollout went non-finite,
        NaN where a proposal was pruned."""
        pruning = Pruning(targets, self._mean_return) if np.isfinite(targets).any() else None
        live_sums, invalid, pruned = self._rollouts.run(policies, pruning)
        fitness = self._mean_return(live_sums)
        bad_policies = (invalid | ~np.isfinite(fitness)) & ~pruned
        fitness[bad_policies] = self.invalid_fitness
        fitness[pruned] = np.nan
        self.stats.n_nonfinite += int(bad_policies.sum())
        self.stats.n_evaluations += len(policies) - int(pruned.sum())
        return fitness

    def _mean_return(self, live_sums: np.ndarray) -> np.ndarray:
        """Fitness from the summed returns of the live start states of each policy."""
        mean = (live_sums + self._absorbed_return) / len(self.start_states)
        return mean / self.horizon if self.per_step else mean


def task_layer(model: Any) -> Any:
    """The model's reward/terminal functions of a state, if it exposes them."""
    for attribute in ("physics_", "physics"):
        task = getattr(model, attribute, None)
        if callable(getattr(task, "terminal", None)) and callable(getattr(task, "reward", None)):
            return task
    return None


def _positive_int(name: str, value: Any) -> int:
    if not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}.")
    return value


def _discount(gamma: float | None, quality: float | None, horizon: int) -> float:
    """``gamma`` itself, or the gamma that leaves weight ``quality`` on the last step."""
    if (gamma is None) == (quality is None):
        raise ValueError(
            f"give exactly one of gamma and quality, got gamma={gamma!r} and quality={quality!r}."
        )
    if quality is not None:
        if not 0 < quality <= 1:
            raise ValueError(f"quality must lie in (0, 1], got {quality!r}.")
        return float(quality ** (1.0 / (horizon - 1))) if horizon > 1 else 1.0
    if not 0 < gamma <= 1:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma!r}.")
    return float(gamma)
