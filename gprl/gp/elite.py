"""Which individuals the paper's local search works on: the best, not tournament winners.

Hein, Udluft & Runkler (2018), §3: auto-cancellation is applied to "a certain amount
(defined by auto cancellation ratio r_a) of the best-performing individuals of one
generation", and terminal mutation to "a certain portion (according to terminal mutation
ratio r_m) of the best-performing individuals for each complexity". The GA listing
(step 3(c)) then creates "N·r_a adjusted individuals from each best".

Readings chosen where the paper is silent:

* *best of the generation*: the ``k`` fittest individuals of the old population, distinct
  by their trees (a reproduced duplicate is not cancelled twice); ties keep population order;
* *best per complexity*: levels are visited best level first (by the fitness of their best
  individual, the simpler level first on a tie) and each level gives its best individual,
  then each its second best, and so on, until ``k`` are chosen — so every complexity level
  gets its best individual refined before any level gets a second;
* fewer distinct individuals than ``k``: the ranking is repeated from the top, so the new
  population still has its share from this operator.

Choosing the best makes the loop elitist: the best individual of every complexity level
(up to ``k`` levels) reaches the next population, improved or unchanged.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

from gprl.gp.individual import PolicyIndividual, fitness_value, tree_identity

__all__ = ["best_individuals", "best_per_complexity", "LOCAL_SEARCH_CHOICES"]

#: How the local-search operators pick their individuals: ``"best"`` as the paper (this
#: module), ``"tournament"`` as the earlier gprl reading (tournament winners).
LOCAL_SEARCH_CHOICES = ("best", "tournament")


def best_individuals(population: Sequence[PolicyIndividual], k: int) -> list[PolicyIndividual]:
    """The ``k`` fittest distinct individuals (the individuals themselves, not copies)."""
    ranked = sorted((population[i] for i in _distinct_positions(population)),
                    key=lambda individual: -fitness_value(individual))
    return _take(ranked, k)


def best_per_complexity(population: Sequence[PolicyIndividual], complexities: Sequence[float],
                        k: int) -> list[PolicyIndividual]:
    """``k`` individuals: the best of every complexity level first, then the second best, ...

    Args:
        population: evaluated individuals.
        complexities: each individual's complexity, in population order.
        k: how many to choose.
    """
    if len(complexities) != len(population):
        raise ValueError(f"got {len(complexities)} complexities for {len(population)} individuals.")
    levels: dict[float, list[PolicyIndividual]] = {}
    for position in _distinct_positions(population):
        levels.setdefault(float(complexities[position]), []).append(population[position])
    ranked_levels = [
        (complexity, sorted(members, key=lambda individual: -fitness_value(individual)))
        for complexity, members in levels.items()
    ]
    ranked_levels.sort(key=lambda level: (-fitness_value(level[1][0]), level[0]))
    by_rank = [individual for rank in itertools.zip_longest(*(members for _, members in ranked_levels))
               for individual in rank if individual is not None]
    return _take(by_rank, k)


def _distinct_positions(population: Sequence[PolicyIndividual]) -> list[int]:
    """Positions of the first occurrence of every distinct individual (by its trees' text)."""
    first: dict[tuple[tuple[str, ...], ...], int] = {}
    for position, individual in enumerate(population):
        first.setdefault(tuple([tree_identity(tree) for tree in individual]), position)
    return list(first.values())


def _take(ranked: list[PolicyIndividual], k: int) -> list[PolicyIndividual]:
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"k must be an int >= 0, got {k!r}.")
    if not ranked or k == 0:
        return []
    return list(itertools.islice(itertools.cycle(ranked), k))
