"""Regression error as a GP fitness: every tree of a generation evaluated on the data at once.

The paper's symbolic-regression baseline scores an equation by its "regression error with
respect to the NN policy" (§4, §5) without saying which; our reading [RECON]: the root mean
squared error, with the mean squared and mean absolute errors selectable. The fitness is the
negated error, so the GP engine maximises it as it does a model return, and the hall of fame
keeps the lowest error per complexity.

All trees are compiled into one population (:func:`~gprl.search.interpreter.compile_population`:
register programs on the CPU, ``tanh`` computed in the kernel: a regression error needs no
torch-exact values) and run over the rows in chunks that stay in cache; a compiled pass
accumulates each tree's error in float64.

A local-search copy matters only if its error ends below its original's (GA listing, step
3(c.vi); ``must_beat``). A row's loss is never negative, float64 addition of non-negative terms
never decreases a sum, and the mean and square root are monotone, so once the error of the
rows summed so far reaches the original's, the copy's final error provably does too: it is
*pruned* (its remaining chunks are not run, its fitness is NaN: not evaluated, as
:class:`~gprl.search.fitness.ModelReturn` reports a pruned copy). Every other tree's error is
computed exactly as without pruning.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from gprl.gp.cache_key import SimplifiedKey
from gprl.search.cache import FitnessCache
from gprl.search.interpreter import compile_population
from gprl.search.program_compiler import ShapeMemo

__all__ = ["METRICS", "RegressionError", "RegressionStats"]

METRICS = ("rmse", "mse", "mae")
INVALID_ERROR_FITNESS = -1.0e18  # a tree that gives NaN or infinity on some row


@dataclass
class RegressionStats:
    """Counters the generation loop reads (the names :class:`~gprl.search.fitness.FitnessStats` uses)."""

    n_calls: int = 0
    n_individuals: int = 0
    n_evaluations: int = 0
    n_cache_hits: int = 0
    n_duplicates: int = 0
    n_nonfinite: int = 0
    n_pruned: int = 0  # local-search copies stopped once they provably could not beat their original
    seconds: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


class RegressionError:
    """Fitness ``−error(tree(X), y)`` of one-tree individuals.

    Args:
        inputs: ``(n_rows, n_features)``; column ``j`` is ``primitive_set.variable_names[j]``.
        targets: ``(n_rows,)``.
        primitive_set: the trees' primitive set.
        metric: ``"rmse"`` (default), ``"mse"`` or ``"mae"``.
        output_bounds: clip each prediction to ``(low, high)`` first (a policy's action
            bounds: an equation is deployed clipped), or None.
        chunk_rows: rows per interpreter call: small enough that a chunk's values for a whole
            population stay in cache (they are read once, by a compiled reduction).
    """

    def __init__(self, inputs: np.ndarray, targets: np.ndarray, primitive_set: Any, *, metric: str = "rmse",
                 output_bounds: tuple[float, float] | None = None, chunk_rows: int = 2048) -> None:
        if metric not in METRICS:
            raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}.")
        self.metric = metric
        self.primitive_set = primitive_set
        self.output_bounds = output_bounds
        self.chunk_rows = chunk_rows
        self.invalid_fitness = INVALID_ERROR_FITNESS
        self._inputs = torch.as_tensor(np.ascontiguousarray(inputs, dtype=np.float32))
        self._targets = np.array(targets, dtype=np.float64)  # a private, writable copy
        self.cache = FitnessCache()
        self.cache_key = SimplifiedKey(primitive_set)
        self.stats = RegressionStats()
        self._shapes = ShapeMemo()  # local-search copies have the shapes of earlier generations' best

    def __call__(self, individuals: Sequence[Any], *, must_beat: Sequence[float] | None = None) -> np.ndarray:
        """Fitness of each individual (a list holding one tree).

        An individual with a finite ``must_beat`` is a local-search proposal: its freshly drawn
        constants are never seen twice, so it skips the cache (as in ``ModelReturn``).
        """
        started = time.perf_counter()
        proposals = [False] * len(individuals) if must_beat is None else [math.isfinite(v) for v in must_beat]
        keys = [("proposal", position) if proposal else self.cache_key(list(individual))
                for position, (individual, proposal) in enumerate(zip(individuals, proposals))]
        fitness = np.empty(len(individuals))
        pending: dict[Any, list[int]] = {}
        for position, key in enumerate(keys):
            if key in pending:
                pending[key].append(position)
                self.stats.n_duplicates += 1
            elif (cached := self.cache.get(key)) is not None:
                fitness[position] = cached
                self.stats.n_cache_hits += 1
            else:
                pending[key] = [position]
        if pending:
            trees = [individuals[positions[0]][0] for positions in pending.values()]
            # the error a copy must end below to matter: its original's (fitness = -error)
            targets = np.array([-must_beat[positions[0]] if proposals[positions[0]] else math.inf
                                for positions in pending.values()])
            errors, pruned = self.errors(trees, must_end_below=targets)
            values = -errors
            bad = ~np.isfinite(values) & ~pruned
            values[bad] = self.invalid_fitness
            values[pruned] = math.nan
            self.stats.n_nonfinite += int(bad.sum())
            self.stats.n_pruned += int(pruned.sum())
            for (key, positions), value in zip(pending.items(), values):
                fitness[positions] = value
                if not (isinstance(key, tuple) and key and key[0] == "proposal"):
                    self.cache.put(key, float(value))
            self.stats.n_evaluations += len(trees) - int(pruned.sum())
        self.stats.n_calls += 1
        self.stats.n_individuals += len(individuals)
        self.stats.seconds += time.perf_counter() - started
        return fitness

    def errors(self, trees: Sequence[Any], *, must_end_below: np.ndarray | None = None,
               ) -> tuple[np.ndarray, np.ndarray]:
        """The metric of each tree on all rows (inf where a prediction is not finite), and which
        trees were pruned (see the module docstring; their error is then a partial one).

        Args:
            must_end_below: per tree, the error it must end strictly below to matter (inf: any).
        """
        population = compile_population(trees, self.primitive_set, kernel_tanh=True, shapes=self._shapes)
        total = np.zeros(len(trees))
        finite = np.ones(len(trees), dtype=bool)
        pruned = np.zeros(len(trees), dtype=bool)
        bounded = None if must_end_below is None else np.isfinite(must_end_below)
        low, high = self.output_bounds if self.output_bounds is not None else (-np.inf, np.inf)
        from gprl.search.program_kernels import stored_loss_kernel

        absolute = self.metric == "mae"
        fused = callable(getattr(population, "add_losses", None))  # compiled programs: no outputs stored
        accumulate = None if fused else stored_loss_kernel()
        inputs = self._inputs.numpy()
        n_rows = len(self._targets)
        for start in range(0, n_rows, self.chunk_rows):
            stop = min(start + self.chunk_rows, n_rows)
            if fused:
                population.add_losses(inputs[start:stop], self._targets[start:stop], low=low, high=high,
                                      absolute=absolute, totals=total, finite=finite, skip=pruned)
            else:
                predictions = population.evaluate(self._inputs[start:stop]).numpy()
                accumulate(predictions, self._targets[start:stop], np.float64(low), np.float64(high), absolute,
                           total, finite)
            if bounded is not None and bounded.any() and stop < n_rows:
                hopeless = bounded & ~pruned & (~finite | (self._error(total, n_rows) >= must_end_below))
                pruned |= hopeless
        return np.where(finite, self._error(total, n_rows), np.inf), pruned

    def _error(self, total: np.ndarray, n_rows: int) -> np.ndarray:
        """The metric from summed row losses (monotone in the sum)."""
        mean = total / n_rows
        return np.sqrt(mean) if self.metric == "rmse" else mean
