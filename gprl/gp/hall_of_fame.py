"""Hall of fame: the best individual found so far at every complexity level, and its Pareto front.

GP optimises the model return only; complexity is handled here. The hall of fame keeps, for
each complexity value, the fittest individual seen in any generation. Its :meth:`front`
keeps an entry only if it beats every simpler entry: the trade-off curve a user picks a
policy from. It deals in trees; turning them into deployable policies (and a
:class:`~gprl.front.ParetoFront`) is the search's job.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from deap import gp

from gprl.gp.complexity import ComplexityWeights, as_complexity_weights, individual_complexity
from gprl.gp.individual import PolicyIndividual, copy_tree, tree_from_prefix_string

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = ["HallOfFameEntry", "ParetoHallOfFame"]

STATE_FORMAT = "gprl-hall-of-fame/1"


@dataclass(frozen=True)
class HallOfFameEntry:
    """One level of the front: complexity, model return and the trees (one per action)."""

    complexity: float
    model_return: float
    trees: tuple[gp.PrimitiveTree, ...] = field(compare=False, repr=False)


@dataclass(frozen=True)
class _Entry:
    complexity: float
    fitness: float
    individual: PolicyIndividual


class ParetoHallOfFame:
    """The fittest individual seen so far at every complexity level.

    Args:
        complexity_weights: how complexity is measured (default: the paper's table, plus
            the user primitives of ``primitive_set`` when given).
        primitive_set: the primitives trees are built from (for user primitives' weights).
    """

    def __init__(
        self,
        complexity_weights: Mapping[str, float] | None = None,
        *,
        primitive_set: PolicyPrimitiveSet | None = None,
    ) -> None:
        if complexity_weights is None and primitive_set is not None:
            complexity_weights = ComplexityWeights.for_primitive_set(primitive_set)
        self.complexity_weights = as_complexity_weights(complexity_weights)
        self.primitive_set = primitive_set
        self._entries: dict[float, _Entry] = {}

    def update(self, individuals: Iterable[PolicyIndividual],
               complexities: Sequence[float] | None = None) -> None:
        """Offer evaluated individuals; each replaces its level's entry if strictly fitter.

        Unevaluated individuals and NaN fitnesses are ignored. Stored entries are copies.

        Args:
            complexities: precomputed complexities, one per individual (else computed).
        """
        individuals = list(individuals)
        if complexities is not None and len(complexities) != len(individuals):
            raise ValueError(f"got {len(complexities)} complexities for "
                             f"{len(individuals)} individuals.")
        for index, individual in enumerate(individuals):
            if not individual.fitness.valid:
                continue
            fitness = float(individual.fitness.values[0])
            if math.isnan(fitness):
                continue
            complexity = (individual_complexity(individual, self.complexity_weights)
                          if complexities is None else complexities[index])
            current = self._entries.get(complexity)
            if current is None or fitness > current.fitness:
                self._entries[complexity] = _Entry(complexity, fitness, individual.copy())

    def __len__(self) -> int:
        return len(self._entries)

    def entries(self) -> list[tuple[float, float, PolicyIndividual]]:
        """``(complexity, fitness, individual)`` for every level, by complexity (copies)."""
        return [(e.complexity, e.fitness, e.individual.copy())
                for e in sorted(self._entries.values(), key=lambda e: e.complexity)]

    def front(self) -> list[HallOfFameEntry]:
        """The non-dominated entries, by complexity: each beats every entry of lower complexity."""
        front, best = [], -math.inf
        for entry in sorted(self._entries.values(), key=lambda e: e.complexity):
            if entry.fitness > best:
                best = entry.fitness
                trees = tuple(copy_tree(tree) for tree in entry.individual)
                front.append(HallOfFameEntry(entry.complexity, entry.fitness, trees))
        return front

    # -- checkpoints ---------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """A JSON-serialisable snapshot: trees as DEAP prefix strings."""
        return {
            "format": STATE_FORMAT,
            "complexity_weights": self.complexity_weights.to_front_format(),
            "complexity_default": self.complexity_weights.default,
            "entries": [
                {"complexity": e.complexity, "fitness": e.fitness,
                 "trees": [str(tree) for tree in e.individual]}
                for e in sorted(self._entries.values(), key=lambda e: e.complexity)
            ],
        }

    @classmethod
    def from_state(
        cls,
        state: Mapping[str, Any],
        primitive_set: PolicyPrimitiveSet,
    ) -> ParetoHallOfFame:
        """Rebuild a hall of fame from :meth:`state` (parsing trees without ``eval``).

        Raises:
            ValueError: not a hall-of-fame state, or a tree that does not parse.
        """
        if not isinstance(state, Mapping) or state.get("format") != STATE_FORMAT:
            found = state.get("format") if isinstance(state, Mapping) else type(state).__name__
            raise ValueError(f"not a hall-of-fame state (format {STATE_FORMAT!r} expected, "
                             f"got {found!r}).")
        weights = ComplexityWeights(state["complexity_weights"],
                                    default=state.get("complexity_default"))
        hall = cls(weights, primitive_set=primitive_set)
        for item in state["entries"]:
            individual = PolicyIndividual(
                tree_from_prefix_string(text, primitive_set) for text in item["trees"]
            )
            individual.fitness.values = (float(item["fitness"]),)
            complexity = item["complexity"]
            hall._entries[complexity] = _Entry(complexity, float(item["fitness"]), individual)
        return hall
