"""Auto-cancellation: the operator that shrinks trees without changing the actions they take.

GP trees grow dead weight (``x - x``, ``mul(x, 1)``, constant subtrees). Removing it keeps the
hall of fame honest about complexity and lets equal policies share one fitness evaluation.
Every rewrite is either exact by construction (constant folding, :mod:`gprl.gp.folding`) or
checked numerically on the caller's states with the reference evaluator
(:mod:`gprl.gp.reference`) before it is accepted, so a simplified policy takes the same
actions as the original.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from deap import gp

from gprl.gp.complexity import (
    ComplexityWeights,
    TreeLimits,
    as_complexity_weights,
    tree_complexity,
)
from gprl.gp.folding import fold_constants
from gprl.gp.individual import PolicyIndividual, copy_tree, tree_identity
from gprl.gp.operators import Operator
from gprl.gp.reference import evaluate_tree_numpy, outputs_match
from gprl.gp.sympy_bridge import simplify_expression, sympy_to_tree, tree_to_sympy

if TYPE_CHECKING:
    import sympy

    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = ["AutoCancellation", "complexity_weights_for", "tree_cost"]


def tree_cost(tree: Sequence[Any], weights: ComplexityWeights) -> tuple[float, int]:
    """(complexity, node count): what auto-cancellation may not increase."""
    return tree_complexity(tree, weights), len(tree)


def complexity_weights_for(primitive_set: PolicyPrimitiveSet,
                           weights: Mapping[str, float] | None) -> ComplexityWeights:
    """The weights to compare trees with: given ones, else the defaults plus user primitives."""
    if weights is not None:
        return as_complexity_weights(weights)
    return ComplexityWeights.for_primitive_set(primitive_set)


# --------------------------------------------------------------------------- the operator


class AutoCancellation(Operator):
    """Shrink each action tree without changing the actions it takes.

    For every tree: fold constants (exact), translate to sympy (which cancels ``x - x``,
    ``x*1``, ``x + 0``, merges ``2*x + 3*x``), try a few cheap rewrites
    (:func:`simplify_expression`), map each back to a tree of the primitive set, and keep
    the least complex one whose outputs equal the original's on ``check_inputs`` (plus an
    all-zero row, where protected division is most fragile). A rewrite is accepted only if
    it is less complex, or equally complex with fewer nodes, and no taller than the
    original (or than ``limits.max_depth`` when ``limits`` is given).

    Since actions do not change, the simplified individual keeps its fitness. Results are
    cached per tree string, so a population full of copies costs little.

    Args:
        primitive_set: the set the trees are built from.
        check_inputs: ``(n, n_variables)`` states to compare outputs on, e.g. training
            start states and states from the data; their number sets the cost of a check.
        complexity_weights: how complexity is measured (default: the paper's table plus
            the user primitives' own complexity).
        limits: tree limits; a rewrite may then be taller than its original up to
            ``limits.max_depth``.
        rtol, atol: tolerance of the output comparison (non-finite outputs must be equal).
        max_nodes: trees larger than this only get constant folding (sympy is slow on
            large expressions).
        cache_size: number of simplified trees remembered.
    """

    name = "auto-cancellation"

    def __init__(
        self,
        primitive_set: PolicyPrimitiveSet,
        check_inputs: np.ndarray,
        *,
        complexity_weights: Mapping[str, float] | None = None,
        limits: TreeLimits | None = None,
        rtol: float = 1e-9,
        atol: float = 1e-9,
        max_nodes: int = 200,
        cache_size: int = 100_000,
    ) -> None:
        variable_names = tuple(primitive_set.variable_names)
        inputs = np.asarray(check_inputs, dtype=np.float64)
        if inputs.ndim != 2 or inputs.shape[1] != len(variable_names) or len(inputs) == 0:
            raise ValueError(
                f"check_inputs must have shape (n >= 1, {len(variable_names)}) with columns "
                f"{', '.join(variable_names)}, got shape {inputs.shape}; pass states from "
                "the data, e.g. transitions.states."
            )
        if not np.all(np.isfinite(inputs)):
            raise ValueError("check_inputs contains non-finite values; pass finite states.")
        if limits is not None and not isinstance(limits, TreeLimits):
            raise TypeError(f"limits must be a TreeLimits or None, got {limits!r}.")
        for label, value in (("max_nodes", max_nodes), ("cache_size", cache_size)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{label} must be a positive int, got {value!r}.")
        self.primitive_set = primitive_set
        self.check_inputs = np.vstack([inputs, np.zeros((1, inputs.shape[1]))])
        self.complexity_weights = complexity_weights_for(primitive_set, complexity_weights)
        self.limits = limits
        self.rtol = float(rtol)
        self.atol = float(atol)
        self.max_nodes = max_nodes
        self.cache_size = cache_size
        self._cache: OrderedDict[tuple[str, ...], list[Any]] = OrderedDict()
        self._sympy_memo: dict[str, sympy.Basic] = {}

    def __repr__(self) -> str:
        return (f"AutoCancellation({self.primitive_set!r}, check_inputs of shape "
                f"{self.check_inputs.shape}, limits={self.limits!r}, rtol={self.rtol}, "
                f"atol={self.atol}, max_nodes={self.max_nodes})")

    def __call__(self, individual: PolicyIndividual,
                 rng: np.random.Generator | None = None) -> PolicyIndividual:
        """Return a simplified copy (same fitness); ``rng`` is unused, for a uniform interface."""
        trees = [self.simplify_tree(tree) for tree in individual]
        if all(new is old for new, old in zip(trees, individual)):
            return individual.copy()
        simplified = PolicyIndividual(copy_tree(tree) for tree in trees)
        if individual.fitness.valid:
            simplified.fitness.values = individual.fitness.values
        return simplified

    def simplify_tree(self, tree: gp.PrimitiveTree) -> gp.PrimitiveTree:
        """The simplest verified equivalent of ``tree`` (``tree`` itself if none is simpler)."""
        identity = tree_identity(tree)
        cached = self._cache.get(identity)
        if cached is not None:
            self._cache.move_to_end(identity)
            return tree if cached is _UNCHANGED else copy_tree(cached)
        best = self._search(tree)
        if len(self._cache) >= self.cache_size:
            self._cache.popitem(last=False)
        self._cache[identity] = _UNCHANGED if best is tree else list(best)
        return best

    def _search(self, tree: gp.PrimitiveTree) -> gp.PrimitiveTree:
        reference = evaluate_tree_numpy(tree, self.primitive_set, self.check_inputs)
        best, best_cost = tree, tree_cost(tree, self.complexity_weights)
        max_height = tree.height if self.limits is None else max(tree.height,
                                                                 self.limits.max_depth)
        folded = fold_constants(tree, self.primitive_set)
        candidates: list[gp.PrimitiveTree | None] = [folded]
        if len(folded) <= self.max_nodes:
            if len(self._sympy_memo) > self.cache_size:
                self._sympy_memo.clear()
            try:
                expression = tree_to_sympy(folded, self.primitive_set, memo=self._sympy_memo)
                expressions = simplify_expression(expression)
            except (TypeError, ValueError, RecursionError):
                expressions = []  # a user primitive's sympy form may not take our symbols
            candidates += [sympy_to_tree(expr, self.primitive_set) for expr in expressions]
        for candidate in candidates:
            if candidate is None or candidate.height > max_height:
                continue
            cost = tree_cost(candidate, self.complexity_weights)
            if cost >= best_cost:
                continue
            outputs = evaluate_tree_numpy(candidate, self.primitive_set, self.check_inputs)
            if outputs_match(reference, outputs, rtol=self.rtol, atol=self.atol):
                best, best_cost = candidate, cost
        return best


_UNCHANGED: list[Any] = []
