"""The paper's GP operators as small classes that take an explicit random generator.

Each operator is an :class:`Operator` with a ``name`` (its entry-point name in the
``gprl.operators`` group) and a ``__call__`` that takes ``rng`` explicitly, so a run is
reproducible from its seed and can be checkpointed with the generator's state. Plugins
subclass these classes.

Selection and crossover are DEAP's own (``deap.tools.selTournament`` and
``deap.gp.cxOnePoint``). They draw from Python's global ``random`` module, so each call runs
inside :func:`python_random_from`: the global state is seeded from the run's generator for
the call and the caller's state put back afterwards. A run stays reproducible from its seed,
and a checkpoint needs only the generator's state.

Every operator returns new individuals and never changes its inputs: a changed policy has
an invalid fitness (it must be evaluated), an unchanged copy keeps its fitness.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import ClassVar

import numpy as np
from deap import gp, tools

from gprl.gp.complexity import TreeLimits, within_limits
from gprl.gp.individual import PolicyIndividual, copy_tree, fitness_value, tree_identity
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = [
    "GaussianConstantMutation",
    "NewRandom",
    "Operator",
    "Reproduction",
    "SubtreeCrossover",
    "TournamentSelection",
]


class Operator:
    """Base class of the GP operators; subclasses set ``name`` and implement ``__call__``."""

    name: ClassVar[str] = "operator"

    def __repr__(self) -> str:
        parameters = ", ".join(f"{key}={value!r}" for key, value in vars(self).items()
                               if not key.startswith("_"))
        return f"{type(self).__name__}({parameters})"


@contextmanager
def python_random_from(rng: np.random.Generator) -> Iterator[None]:
    """Seed Python's global ``random`` from ``rng`` for one DEAP call, then restore it.

    DEAP's operators take no generator; this gives each call a state drawn from the run's
    own generator (one draw per call), so DEAP's choices follow the run's seed, and leaves
    whatever state the caller had in ``random`` untouched.
    """
    saved = random.getstate()
    random.seed(int(rng.integers(2**63)))
    try:
        yield
    finally:
        random.setstate(saved)


class TournamentSelection(Operator):
    """Select individuals by tournaments of ``size``: ``deap.tools.selTournament``.

    As in DEAP, the entrants of a tournament are drawn with replacement (gprl's own version
    drew distinct entrants). A policy whose fitness is NaN loses against every other entrant.
    """

    name = "tournament"

    def __init__(self, size: int = 3) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"tournament size must be a positive int, got {size!r}.")
        self.size = size

    def __call__(self, individuals: Sequence[PolicyIndividual], k: int,
                 rng: np.random.Generator) -> list[PolicyIndividual]:
        """Return ``k`` winners (the individuals themselves, not copies).

        Raises:
            ValueError: an empty population, ``k < 0`` or an unevaluated individual.
        """
        if not individuals:
            raise ValueError("cannot select from an empty population.")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"k must be an int >= 0, got {k!r}.")
        for individual in individuals:
            fitness_value(individual)  # refuses unevaluated individuals, naming them
        with python_random_from(rng):
            return tools.selTournament(list(individuals), int(k), tournsize=self.size, fit_attr="tournament_key")


class SubtreeCrossover(Operator):
    """Typed one-point subtree crossover on one action tree (``deap.gp.cxOnePoint``), within limits.

    One tree index is drawn (the same for both parents, since trees are per action); DEAP
    then swaps two subtrees of a type both trees hold, the roots excluded. As in DEAP, a
    single-node tree takes no part in crossover (gprl's own version swapped whole one-node
    trees), and the children are then copies of their parents with their fitness. A child
    that breaks ``limits`` is replaced by a copy of its parent.
    """

    name = "subtree-crossover"

    def __init__(self, limits: TreeLimits | None = None, *,
                 complexity_weights: Mapping[str, float] | None = None) -> None:
        self.limits = TreeLimits() if limits is None else limits
        if not isinstance(self.limits, TreeLimits):
            raise TypeError(f"limits must be a TreeLimits, got {type(limits).__name__}.")
        self.complexity_weights = complexity_weights

    def __call__(self, parent1: PolicyIndividual, parent2: PolicyIndividual,
                 rng: np.random.Generator) -> tuple[PolicyIndividual, PolicyIndividual]:
        """Return two children; the parents are not changed."""
        if len(parent1) != len(parent2) or not parent1:
            raise ValueError(f"parents must have the same, non-zero number of action trees, "
                             f"got {len(parent1)} and {len(parent2)}.")
        index = int(rng.integers(len(parent1)))
        swapped = swap_subtrees(parent1[index], parent2[index], rng)
        if swapped is None:
            return parent1.copy(), parent2.copy()
        children = []
        for parent, tree in zip((parent1, parent2), swapped):
            child = parent.copy(keep_fitness=False)
            child[index] = tree
            keep = within_limits(child, self.limits, self.complexity_weights)
            children.append(child if keep else parent.copy())
        return children[0], children[1]


def swap_subtrees(tree1: gp.PrimitiveTree, tree2: gp.PrimitiveTree,
                  rng: np.random.Generator) -> tuple[gp.PrimitiveTree, gp.PrimitiveTree] | None:
    """DEAP's one-point crossover on copies; None when DEAP changed nothing (no common type)."""
    child1, child2 = copy_tree(tree1), copy_tree(tree2)
    with python_random_from(rng):
        gp.cxOnePoint(child1, child2)
    if tree_identity(child1) == tree_identity(tree1) and tree_identity(child2) == tree_identity(tree2):
        return None
    return child1, child2


class Reproduction(Operator):
    """Copy an individual unchanged (its fitness stays valid)."""

    name = "reproduction"

    def __call__(self, individual: PolicyIndividual,
                 rng: np.random.Generator | None = None) -> PolicyIndividual:
        """Return an independent copy; ``rng`` is accepted for a uniform interface."""
        return individual.copy()


class GaussianConstantMutation(Operator):
    """Propose copies whose constants are redrawn as ``z' ~ N(z, (relative_sigma * |z|)^2)``.

    Only proposes: the caller evaluates the copies and keeps the best one if it beats the
    original (:meth:`select_improvement`). Depth, size and complexity do not change.
    """

    name = "gaussian-constant-mutation"

    def __init__(self, n_copies: int = 10, relative_sigma: float = 0.1) -> None:
        if isinstance(n_copies, bool) or not isinstance(n_copies, int) or n_copies < 1:
            raise ValueError(f"n_copies must be a positive int, got {n_copies!r}.")
        if not relative_sigma > 0:
            raise ValueError(f"relative_sigma must be positive, got {relative_sigma!r}.")
        self.n_copies = n_copies
        self.relative_sigma = float(relative_sigma)

    def __call__(self, individual: PolicyIndividual,
                 rng: np.random.Generator) -> list[PolicyIndividual]:
        """Same as :meth:`propose` with ``n_copies`` copies."""
        return self.propose(individual, rng)

    def copy_sigmas(self, n_copies: int) -> float | np.ndarray:
        """Relative standard deviation of the draws: one for all copies, or ``(n_copies, 1)``.

        Subclasses override this to vary the step size between copies (a schedule of
        scales, say) and inherit everything else.
        """
        return self.relative_sigma

    def propose(self, individual: PolicyIndividual, rng: np.random.Generator,
                n_copies: int | None = None) -> list[PolicyIndividual]:
        """Return mutated copies (fitness invalid); ``[]`` when there is no constant."""
        count = self.n_copies if n_copies is None else n_copies
        positions = [(t, p) for t, tree in enumerate(individual)
                     for p, node in enumerate(tree) if isinstance(node, Constant)]
        if not positions or count < 1:
            return []
        values = np.array([individual[t][p].value for t, p in positions])
        draws = rng.normal(values, self.copy_sigmas(count) * np.abs(values),
                           size=(count, len(values)))
        copies = []
        for row in draws:  # each copy built in one pass: its constants new, every other node shared
            values = iter(row.tolist())
            copies.append(PolicyIndividual(
                gp.PrimitiveTree([Constant(next(values)) if isinstance(node, Constant) else node for node in tree])
                for tree in individual))
        return copies

    @staticmethod
    def select_improvement(original: PolicyIndividual,
                           copies: Sequence[PolicyIndividual]) -> PolicyIndividual:
        """The fittest evaluated copy if it beats ``original``, else ``original``.

        Raises:
            ValueError: the original or a copy has not been evaluated.
        """
        best, best_fitness = original, fitness_value(original)
        for copy in copies:
            fitness = fitness_value(copy)
            if fitness > best_fitness:  # NaN never compares greater
                best, best_fitness = copy, fitness
        return best


class NewRandom(Operator):
    """A brand-new random individual from an initializer (default: ``GrowInitializer()``)."""

    name = "new-random"

    def __init__(self, initializer: Callable[..., PolicyIndividual] | None = None) -> None:
        if initializer is None:
            from gprl.gp.init import GrowInitializer  # init imports this module

            initializer = GrowInitializer()
        if not callable(initializer):
            raise TypeError(f"initializer must be callable as initializer(primitive_set, rng, "
                            f"n_trees), got {initializer!r}.")
        self.initializer = initializer

    def __call__(self, primitive_set: PolicyPrimitiveSet, rng: np.random.Generator,
                 n_trees: int = 1) -> PolicyIndividual:
        """Return ``initializer(primitive_set, rng, n_trees)``."""
        return self.initializer(primitive_set, rng, n_trees)
