"""GPRL: genetic programming for reinforcement learning, as an estimator.

``GPRL(...)`` only stores its keyword-only parameters; ``fit(model, transitions)`` validates
them, runs the search (:class:`~gprl.search.loop.SearchRun`, the generation loop) and sets
the learned attributes ending in ``_``. Operators, primitive sets and world models can come
from plugins (``docs/plugins.md``).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from gprl.exceptions import NotFittedError
from gprl.gp.elite import LOCAL_SEARCH_CHOICES
from gprl.gp.primitive_set import PolicyPrimitiveSet
from gprl.search.checkpoint import read_checkpoint
from gprl.search.input_normalization import NormalizationSetting
from gprl.search.loop import SearchRun
from gprl.search.records import Callback, GenerationRecord

__all__ = ["GPRL", "GenerationRecord"]


class GPRL:
    """Genetic programming for reinforcement learning on a world model.

    Args:
        population_size: individuals per generation.
        n_generations: generations after the initial population (the main stopping rule).
        max_seconds: also stop after this wall time of one ``fit`` (a resumed run gets it afresh; not
            reproducible across machines).
        stagnation_generations: also stop when the best fitness has not improved for this many.
        crossover_rate, reproduction_rate, cancellation_rate, mutation_rate, new_random_rate:
            shares of each new population made by each operator; they must sum to 1.
        tournament_size: entrants per selection tournament.
        local_search: how auto-cancellation and terminal mutation pick their individuals:
            ``"best"`` as the paper (§3, GA listing step 3(c)): cancellation on the
            N·r_a best of the generation, mutation on the N·r_m best taken per complexity
            level (:mod:`gprl.gp.elite`); ``"tournament"``: tournament winners, as gprl
            did before (kept for the ablation in ``examples/local_search_ablation.py``).
        n_mutation_copies: copies proposed per terminal mutation; the best replaces the
            original only if strictly better. None: N·r_a, "N·r_a adjusted individuals from
            each best" (GA listing, step 3(c.iv)): 10 for MC, 100 for CPB and IB.
        min_depth, max_depth, max_nodes, max_complexity: tree limits for every operator.
        complexity_weights: overrides of the paper's complexity table (by front-format name).
        primitives: ``"default"``, a registered primitive-set name (entry points
            ``gprl.primitives``) or a ``PolicyPrimitiveSet`` factory ``f(variable_names)``.
        operators: replace built-in operators, keyed by role (``init``, ``selection``,
            ``crossover``, ``reproduction``, ``cancellation``, ``mutation``), by a name
            registered in ``gprl.operators``, a class (built with the arguments the role's
            protocol in :mod:`gprl.gp.roles` documents) or an instance implementing it.
        n_start_states: model rollouts per individual.
        start_states: ``"initial"`` (the benchmark's start distribution) or ``"data"``.
        horizon, gamma, quality, per_step: the return; default from the benchmark.
        normalize_inputs: what policies read, ``(x − mean)/std``: None (default) the training
            data's statistics for history models (the IB, as the paper) and raw values
            otherwise; ``True``/``"data"``, ``False``, a benchmark's named constants
            (``"paper"`` for the IB: the paper's, Fig. 8) or ``{state: (mean, std)}``; see
            :mod:`gprl.search.input_normalization`.
        constant_probability: chance that a new random tree's float leaf is a constant rather
            than a variable; None (default): uniform over the terminals, 1/181 on the IB's
            180 lagged inputs, 1/5 on cart-pole (the paper states no value).
        checkpoint_path, checkpoint_every: write a checkpoint every N generations.
        callbacks: called with each ``GenerationRecord``; returning True stops the run.
        backend: where each generation's rollouts run: ``"local"`` (this process), ``"ray"``
            (actors on a Ray cluster, started locally or joined via ``RAY_ADDRESS``), or a
            :class:`gprl.distributed.ray_backend.RayBackend` for its options (address,
            workers, threads). The fitness values, and so the run, are the same on every backend.
        seed: the single source of randomness of the run.
        progress: show a progress bar over the generations; None: when a person watches (a
            terminal or a notebook). verbose: log each generation.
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
        local_search: str = "best",
        n_mutation_copies: int | None = None,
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
        normalize_inputs: NormalizationSetting = None,
        constant_probability: float | None = None,
        checkpoint_path: str | Path | None = None,
        checkpoint_every: int = 10,
        callbacks: Sequence[Callback] = (),
        backend: Any = "local",
        seed: int | None = 0,
        progress: bool | None = None,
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
        self.local_search = local_search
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
        self.constant_probability = constant_probability
        self.checkpoint_path = checkpoint_path
        self.checkpoint_every = checkpoint_every
        self.callbacks = callbacks
        self.backend = backend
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

        With an ensemble model (one that has ``members``), every front entry is also scored on
        each member (``FrontEntry.member_returns``). Sets ``pareto_front_``, ``hall_of_fame_``, ``history_``, ``front_history_``,
        ``population_``, ``primitive_set_``, ``fitness_stats_`` and ``start_states_``.
        """
        self._validate()
        run = SearchRun(self, model, transitions, physics)
        try:
            if resume:
                run.restore(read_checkpoint(self._checkpoint_file()))
            else:
                run.initialise()
                if self.checkpoint_path is not None:  # a run killed from now on resumes without rescoring
                    run.save_checkpoint(run.seconds_elapsed)
            run.evolve()
        finally:
            run.close()
        self.pareto_front_ = run.pareto_front()
        members = getattr(model, "members", None)  # an ensemble: score each entry on every member too
        if members:
            from gprl.search.member_returns import with_member_returns

            self.pareto_front_ = with_member_returns(self.pareto_front_, run.fitness, members)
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
            if value is None and name == "n_mutation_copies":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}.")
        if isinstance(self.n_generations, bool) or not isinstance(self.n_generations, int) or self.n_generations < 0:
            raise ValueError(f"n_generations must be an int >= 0, got {self.n_generations!r}.")
        rates = self.rates()
        if any(rate < 0 for rate in rates.values()) or not math.isclose(sum(rates.values()), 1.0, abs_tol=1e-9):
            listed = ", ".join(f"{name}={rate}" for name, rate in rates.items())
            raise ValueError(f"operator rates must be non-negative and sum to 1, got {listed} (sum {sum(rates.values())}).")
        if self.local_search not in LOCAL_SEARCH_CHOICES:
            raise ValueError(f"local_search must be one of {', '.join(map(repr, LOCAL_SEARCH_CHOICES))}, "
                             f"got {self.local_search!r}.")
        if self.constant_probability is not None and not (
                isinstance(self.constant_probability, (int, float)) and 0 <= self.constant_probability <= 1):
            raise ValueError(f"constant_probability must be in [0, 1] or None, got {self.constant_probability!r}.")
        if self.start_states not in ("initial", "data"):
            raise ValueError(f"start_states must be 'initial' or 'data', got {self.start_states!r}.")

    def mutation_copies(self) -> int:
        """Copies per terminal mutation: ``n_mutation_copies``, or N·r_a (at least 1) when None."""
        if self.n_mutation_copies is not None:
            return self.n_mutation_copies
        return max(1, round(self.cancellation_rate * self.population_size))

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
