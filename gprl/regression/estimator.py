"""``gprl.SymbolicRegressor``: GPRL's GP engine as a scikit-learn regressor.

The paper's second baseline fits equations to a good policy's actions by symbolic regression
(§4, Fig. 2 (C)): "the same GP engine and hall of fame with fitness = regression error". So
this estimator runs exactly the generation loop of :class:`~gprl.GPRL` -- grow
initialisation, tournament selection, subtree crossover, auto-cancellation, terminal mutation
as local search, the paper's complexity weights and a Pareto hall of fame per complexity --
with :class:`~gprl.regression.fitness.RegressionError` in place of the model return. Its
result is a front as well: the lowest error for every complexity (``pareto_front_``).

It follows scikit-learn's estimator conventions (parameters stored as given, ``fit(X, y)``
returning ``self``, ``predict``, ``score`` as R², ``get_params``/``set_params``, input
validation, fitted attributes ending in ``_``) and passes ``check_estimator`` with the
``poor_score`` tag: at the small population a check runs it with, a few generations do not
reach the R² the check asks of every regressor.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import sympy
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from gprl.expressions.names import is_valid_variable_name
from gprl.front import FrontEntry
from gprl.policy import Policy
from gprl.regression.data_change import adopt_rounded_data
from gprl.regression.fitness import RegressionError
from gprl.search.checkpoint import read_checkpoint, search_parameters
from gprl.search.estimator import GPRL
from gprl.search.front_building import printed_front
from gprl.search.loop import SearchRun

__all__ = ["SymbolicRegressor"]

#: The GP settings a SymbolicRegressor passes on to the engine (GPRL's parameters of the same name).
ENGINE_PARAMETERS = (
    "population_size", "n_generations", "max_seconds", "stagnation_generations", "crossover_rate",
    "reproduction_rate", "cancellation_rate", "mutation_rate", "new_random_rate", "tournament_size",
    "local_search", "n_mutation_copies", "min_depth", "max_depth", "max_nodes", "max_complexity",
    "complexity_weights", "primitives", "constant_probability", "checkpoint_path", "checkpoint_every", "seed",
    "progress", "verbose",
)


class SymbolicRegressor(RegressorMixin, BaseEstimator):
    """Symbolic regression by GPRL's GP engine; a front of equations, the best per complexity.

    Args:
        metric: the regression error minimised: ``"rmse"`` (default), ``"mse"`` or ``"mae"``.
        output_bounds: clip every prediction to ``(low, high)`` before the error (imitating
            a policy whose actions are clipped), or None.
        chunk_rows: rows per interpreter call while scoring (bounds memory).
        checkpoint_path, checkpoint_every: write the search state to this JSON file every so
            many generations (and its fitness cache beside it, as :class:`~gprl.GPRL` does).
        resume: with ``checkpoint_path`` holding a checkpoint, ``fit`` continues that search
            (refused if it was of other settings or other ``X``, ``y``) instead of starting
            afresh; Table 2's SR populations take longer than a working session.
        population_size, n_generations, ...: the GP engine's settings, as :class:`~gprl.GPRL`
            documents them (Table 2 of the paper: MC 1,000 / 1,000; CPB and IB 10,000 / 1,000).
        n_mutation_copies: copies per terminal mutation; 10 here [RECON], where GPRL's
            default is N·r_a (the GA listing): at Table 2's SR population of 10,000 that would
            be 1,000 copies of each of the 1,000 best, 10⁶ regressions on 70,000 rows per
            generation; None gives N·r_a.

    Attributes (after ``fit``):
        pareto_front_: DataFrame, one row per front entry by complexity: ``complexity``,
            ``error`` (the metric on the training data) and ``expression`` (front format).
        best_complexity_: the complexity of the entry with the lowest error, used by
            ``predict`` unless told otherwise.
        history_: one row per generation (best fitness = −error, front size, seconds...).
        trees_: per front complexity, the GP tree in DEAP's prefix form (what
            :func:`~gprl.gp.individual.tree_from_prefix_string` reads back).
        feature_names_: the equations' variable names (the DataFrame's columns where they
            are valid names, else ``x0, x1, ...``); n_features_in_ and feature_names_in_ as
            scikit-learn sets them.
    """

    def __init__(
        self,
        *,
        metric: str = "rmse",
        output_bounds: tuple[float, float] | None = None,
        chunk_rows: int = 2048,
        population_size: int = 1000,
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
        n_mutation_copies: int | None = 10,
        min_depth: int = 1,
        max_depth: int = 5,
        max_nodes: int = 100,
        max_complexity: float = 100,
        complexity_weights: Mapping[str, float] | None = None,
        primitives: Any = "default",
        constant_probability: float | None = None,
        checkpoint_path: str | None = None,
        checkpoint_every: int = 10,
        resume: bool = False,
        seed: int | None = 0,
        progress: bool | None = False,
        verbose: bool = False,
    ) -> None:
        self.metric = metric
        self.output_bounds = output_bounds
        self.chunk_rows = chunk_rows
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
        self.constant_probability = constant_probability
        self.checkpoint_path = checkpoint_path
        self.checkpoint_every = checkpoint_every
        self.resume = resume
        self.seed = seed
        self.progress = progress
        self.verbose = verbose

    def __sklearn_tags__(self) -> Any:
        tags = super().__sklearn_tags__()
        tags.regressor_tags.poor_score = True
        return tags

    # ------------------------------------------------------------------ fitting
    def fit(self, X: Any, y: Any) -> SymbolicRegressor:
        """Evolve equations ``y ≈ f(X)``; ``X`` ``(n_samples, n_features)``, ``y`` ``(n_samples,)``."""
        X, y = validate_data(self, X, y, y_numeric=True, dtype=np.float64)
        names = getattr(self, "feature_names_in_", None)
        self.feature_names_ = (tuple(str(name) for name in names)
                               if names is not None and all(is_valid_variable_name(str(n)) for n in names)
                               else tuple(f"x{index}" for index in range(X.shape[1])))
        engine = GPRL(**{name: getattr(self, name) for name in ENGINE_PARAMETERS})
        engine._validate()
        run = RegressionRun(engine, X, y, self.feature_names_, metric=self.metric,
                            output_bounds=self.output_bounds, chunk_rows=self.chunk_rows)
        if self.resume and self.checkpoint_path is not None and Path(self.checkpoint_path).is_file():
            run.restore(read_checkpoint(self.checkpoint_path))
        else:
            run.initialise()
            if self.checkpoint_path is not None:
                run.save_checkpoint(run.seconds_elapsed)
        run.evolve()
        low, high = self.output_bounds if self.output_bounds is not None else (-np.inf, np.inf)
        entries = printed_front(
            (FrontEntry(complexity, fitness, Policy.from_tree(list(individual), run.primitive_set,
                                                             action_low=low, action_high=high), tuple(individual))
             for complexity, fitness, individual in run.hall_of_fame.entries()),
            run.weights,
        )
        self.policies_ = {entry.complexity: entry.policy for entry in entries}
        self.trees_ = {entry.complexity: str(entry.trees[0]) for entry in entries}
        self.pareto_front_ = pd.DataFrame({
            "complexity": [entry.complexity for entry in entries],
            "error": [-entry.model_return for entry in entries],
            "expression": [str(entry.policy) for entry in entries],
        })
        self.best_complexity_ = float(self.pareto_front_.loc[self.pareto_front_["error"].idxmin(), "complexity"])
        self.history_, _ = run.histories()
        return self

    # ---------------------------------------------------------------- prediction
    def predict(self, X: Any, complexity: float | None = None) -> np.ndarray:
        """Predictions of the front entry of ``complexity`` (default: the lowest-error one)."""
        check_is_fitted(self, "policies_")
        X = validate_data(self, X, reset=False, dtype=np.float64)
        return self._policy(complexity).raw_outputs(X)[:, 0].clip(*self._bounds())

    def sympy(self, complexity: float | None = None) -> sympy.Expr:
        """The chosen entry's equation as a sympy expression over the feature names."""
        check_is_fitted(self, "policies_")
        return self._policy(complexity).expressions[0]

    def latex(self, complexity: float | None = None) -> str:
        """The chosen entry's equation in LaTeX."""
        check_is_fitted(self, "policies_")
        return self._policy(complexity).to_latex()

    def _policy(self, complexity: float | None) -> Policy:
        level = self.best_complexity_ if complexity is None else float(complexity)
        if level not in self.policies_:
            raise ValueError(f"the front has no entry of complexity {complexity!r}; its complexities are "
                             f"{', '.join(f'{c:g}' for c in self.policies_)}.")
        return self.policies_[level]

    def _bounds(self) -> tuple[float, float]:
        return self.output_bounds if self.output_bounds is not None else (-np.inf, np.inf)


class RegressionRun(SearchRun):
    """The generation loop of a GPRL run, scoring one-tree individuals by regression error."""

    def __init__(self, search: GPRL, inputs: np.ndarray, targets: np.ndarray, names: tuple[str, ...], *,
                 metric: str, output_bounds: tuple[float, float] | None, chunk_rows: int) -> None:
        from gprl.search.problem import primitive_set_for

        self.search = search
        self.model = self.transitions = self.benchmark = self.physics = None
        self.history, self.n_actions = 0, 1
        self.variables = names
        self.primitive_set = primitive_set_for(search.primitives, names)
        self.rng = np.random.default_rng(search.seed)
        self.inputs = inputs
        self.fitness = RegressionError(inputs, targets, self.primitive_set, metric=metric,
                                       output_bounds=output_bounds, chunk_rows=chunk_rows)
        self._regression = {"metric": metric, "output_bounds": output_bounds, "chunk_rows": chunk_rows,
                            "variables": names, "data_sha256": _data_digest(inputs, targets)}
        self._set_up_search()

    def checkpoint_parameters(self) -> dict[str, Any]:
        """The engine's settings and the regression's: metric, bounds, chunking and a digest of the data."""
        return search_parameters({**self.search.get_params(), "regression": self._regression})

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from a checkpoint, also one written on these data as rounded by another CPU
        (see :mod:`gprl.regression.data_change`)."""
        super().restore(adopt_rounded_data(state, self.checkpoint_parameters(), self.fitness, self.primitive_set,
                                           str(self.search.checkpoint_path)))

    def _check_inputs(self) -> np.ndarray:
        """Rows that auto-cancellation must keep every prediction unchanged on."""
        rows = np.random.default_rng(0).choice(len(self.inputs), size=min(1000, len(self.inputs)), replace=False)
        return self.inputs[rows]


def _data_digest(inputs: np.ndarray, targets: np.ndarray) -> str:
    """SHA-256 of the training data as the fitness sees it, so a checkpoint resumes only on the same data."""
    digest = hashlib.sha256()
    for array in (np.ascontiguousarray(inputs, dtype=np.float64), np.ascontiguousarray(targets, dtype=np.float64)):
        digest.update(str(array.shape).encode())
        digest.update(array.tobytes())
    return digest.hexdigest()
