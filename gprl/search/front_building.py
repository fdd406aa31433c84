"""The front a search hands over: its hall of fame as deployable policies, each listed at the
complexity of the expression it prints, with what scoring them meant."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from gprl.front import FrontEntry, ParetoFront
from gprl.gp.complexity import ComplexityWeights, text_complexity
from gprl.policy import Normalization, Policy

if TYPE_CHECKING:
    from gprl.search.loop import SearchRun

__all__ = ["normalization_for", "printed_front", "search_front"]


def search_front(run: SearchRun) -> ParetoFront:
    """The hall of fame's front of ``run`` as deployable policies (the invalid-fitness sentinel left out)."""
    normalization = normalization_for(run.model.state_names, run.normalization)
    policy_options = {
        "action_low": tuple(run.model.action_low),
        "action_high": tuple(run.model.action_high),
        "normalization": normalization,
        "history": run.history,
        "action_names": tuple(run.model.action_names),
    }
    entries = printed_front(
        (FrontEntry(complexity, fitness, Policy.from_tree(list(individual), run.primitive_set, **policy_options),
                    tuple(individual))
         for complexity, fitness, individual in run.hall_of_fame.entries()
         if fitness > run.fitness.invalid_fitness),  # the sentinel is no return to show
        run.weights,
    )
    return ParetoFront(
        tuple(entries),
        benchmark=getattr(run.transitions, "benchmark", None),
        variables=tuple(run.model.state_names),
        actions=tuple(run.model.action_names),
        action_low=tuple(run.model.action_low),
        action_high=tuple(run.model.action_high),
        history=run.history,
        normalization=None if normalization is None else Normalization.from_dict(normalization),
        division_epsilon=run.primitive_set.division_epsilon,
        complexity_weights=run.weights.to_front_format(),
        fitness_info={
            "source": "model",
            "horizon": run.horizon,
            "gamma": run.gamma,
            "start_states": run.search.start_states,
            "n_start_states": run.search.n_start_states,
            "per_step": run.per_step,
        },
    )


def printed_front(entries: Iterable[FrontEntry], weights: ComplexityWeights) -> list[FrontEntry]:
    """The non-dominated entries, each at the complexity of the expression it prints.

    The hall of fame keys individuals by their trees' complexity; the printed (simplified)
    expression can be simpler (``69.51*rho_dot - 1`` from a larger tree). Entries are moved to
    their printed complexity, the fittest per level kept (the first, from the simpler tree, of
    equals), and an entry kept only if it beats every simpler one. Expressions outside the
    front-format grammar (user primitives) keep their trees' complexity.
    """
    best: dict[float, FrontEntry] = {}
    for entry in entries:
        try:
            complexity = text_complexity(entry.policy.expression_strings, entry.policy.variable_names, weights)
        except ValueError:
            complexity = entry.complexity
        current = best.get(complexity)
        if current is None or entry.model_return > current.model_return:
            best[complexity] = FrontEntry(complexity, entry.model_return, entry.policy, entry.trees)
    front, best_return = [], -math.inf
    for complexity in sorted(best):
        if best[complexity].model_return > best_return:
            best_return = best[complexity].model_return
            front.append(best[complexity])
    return front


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
