"""The paper's grow initialisation: a random depth, and one child that always goes deepest.

For each tree a depth ``d ~ U[min_depth, max_depth]`` is drawn. A node asked for depth
``d > 0`` is a function of the required type; one randomly chosen child is grown to depth
``d - 1`` exactly, every other child to a random depth in ``[0, d - 1]``; at depth 0 the node
is a terminal. So a tree drawn with depth ``d`` has height exactly ``d``, and sizes spread
widely between the full tree and a single path.

Generation is typed and never fails on a type without terminals (e.g. ``bool`` when
``true``/``false`` are excluded): only depths at which a subtree of the type can be completed
are chosen (see :meth:`PolicyPrimitiveSet.feasible_heights`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from deap import gp

from gprl.gp.complexity import ComplexityWeights, TreeLimits, within_limits
from gprl.gp.individual import PolicyIndividual
from gprl.gp.operators import Operator
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = ["GrowInitializer", "TreeLimits", "grow_tree", "within_limits"]


def grow_tree(
    primitive_set: PolicyPrimitiveSet,
    rng: np.random.Generator,
    depth: int,
    output_type: type = float,
    *,
    constant_probability: float | None = None,
) -> gp.PrimitiveTree:
    """Grow one tree of height ``depth`` (the nearest feasible height when ``depth`` is not).

    Args:
        constant_probability: chance that a float leaf is a constant rather than a variable
            (``None``: every terminal is equally likely, as in DEAP).
    """
    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 0:
        raise ValueError(f"depth must be an int >= 0, got {depth!r}.")
    primitive_set.validate()
    nodes: list = []
    _grow(primitive_set, rng, output_type, int(depth), nodes, constant_probability)
    return gp.PrimitiveTree(nodes)


def _feasible_depth(primitive_set: PolicyPrimitiveSet, type_: type, depth: int) -> int:
    if primitive_set.can_complete(type_, depth):
        return depth
    lower = primitive_set.feasible_heights(type_, depth)
    if lower:
        return lower[-1]
    minimum = primitive_set.minimum_depth(type_)
    if minimum is None:  # validate() rules this out for every reachable type
        raise ValueError(f"no tree of type {type_.__name__} can be built with {primitive_set!r}.")
    return minimum


def _grow(primitive_set: PolicyPrimitiveSet, rng: np.random.Generator, type_: type,
          depth: int, nodes: list, constant_probability: float | None) -> None:
    depth = _feasible_depth(primitive_set, type_, depth)
    if depth == 0:
        nodes.append(_draw_terminal(primitive_set, rng, type_, constant_probability))
        return
    choices = primitive_set.function_choices(type_, depth)
    node, positions = choices[rng.integers(len(choices))]
    designated = positions[rng.integers(len(positions))]
    nodes.append(node)
    for position, argument_type in enumerate(node.args):
        if position == designated:
            child_depth = depth - 1
        else:
            heights = primitive_set.feasible_heights(argument_type, depth - 1)
            child_depth = heights[rng.integers(len(heights))]
        _grow(primitive_set, rng, argument_type, child_depth, nodes, constant_probability)


def _draw_terminal(primitive_set: PolicyPrimitiveSet, rng: np.random.Generator, type_: type,
                   constant_probability: float | None):
    terminals = primitive_set.terminals(type_)
    if constant_probability is not None and Constant in terminals:
        others = [t for t in terminals if t is not Constant]
        if not others or rng.random() < constant_probability:
            return Constant.draw(rng, *primitive_set.constant_range)
        return others[rng.integers(len(others))]
    terminal = terminals[rng.integers(len(terminals))]
    if terminal is Constant:
        return Constant.draw(rng, *primitive_set.constant_range)
    return terminal


class GrowInitializer(Operator):
    """Draw random policies with the paper's grow method, within size limits.

    A policy whose trees break a limit (depth, total nodes, total complexity) is drawn
    again, up to ``max_attempts`` times, so every returned policy respects
    :attr:`limits`. The retries shift the size distribution a little towards smaller trees.

    Args:
        min_depth, max_depth: range of the drawn tree depth ``d`` (and the depth limit).
        max_nodes, max_complexity: limits for the whole policy (summed over action trees).
        complexity_weights: weights for ``max_complexity`` (default: the paper's table
            plus the primitive set's user primitives).
        constant_probability: see :func:`grow_tree`.
        max_attempts: draws per policy before giving up with a ``RuntimeError``.
    """

    name = "grow"

    def __init__(
        self,
        min_depth: int = 1,
        max_depth: int = 5,
        max_nodes: int = 100,
        max_complexity: float = 100,
        *,
        complexity_weights: Mapping[str, float] | None = None,
        constant_probability: float | None = None,
        max_attempts: int = 1000,
    ) -> None:
        if isinstance(min_depth, bool) or not isinstance(min_depth, int) or min_depth < 0:
            raise ValueError(f"min_depth must be an int >= 0, got {min_depth!r}.")
        if isinstance(max_depth, bool) or not isinstance(max_depth, int) or max_depth < min_depth:
            raise ValueError(f"max_depth must be an int >= min_depth ({min_depth}), "
                             f"got {max_depth!r}.")
        if constant_probability is not None and not 0 <= constant_probability <= 1:
            raise ValueError(f"constant_probability must be in [0, 1] or None, "
                             f"got {constant_probability!r}.")
        if not isinstance(max_attempts, int) or max_attempts < 1:
            raise ValueError(f"max_attempts must be a positive int, got {max_attempts!r}.")
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.limits = TreeLimits(max_depth, max_nodes, max_complexity)
        self.complexity_weights = complexity_weights
        self.constant_probability = constant_probability
        self.max_attempts = max_attempts

    def tree(self, primitive_set: PolicyPrimitiveSet, rng: np.random.Generator,
             output_type: type = float) -> gp.PrimitiveTree:
        """One tree of a random depth in ``[min_depth, max_depth]`` (no size check)."""
        depth = int(rng.integers(self.min_depth, self.max_depth + 1))
        return grow_tree(primitive_set, rng, depth, output_type,
                         constant_probability=self.constant_probability)

    def __call__(self, primitive_set: PolicyPrimitiveSet, rng: np.random.Generator,
                 n_trees: int = 1) -> PolicyIndividual:
        """A new random policy with ``n_trees`` action trees (fitness invalid).

        Raises:
            RuntimeError: no policy within the limits after ``max_attempts`` draws.
        """
        if isinstance(n_trees, bool) or not isinstance(n_trees, (int, np.integer)) or n_trees < 1:
            raise ValueError(f"n_trees must be a positive int (one tree per action), "
                             f"got {n_trees!r}.")
        weights = self.complexity_weights
        if weights is None:
            weights = ComplexityWeights.for_primitive_set(primitive_set)
        for _ in range(self.max_attempts):
            individual = PolicyIndividual(self.tree(primitive_set, rng) for _ in range(n_trees))
            if within_limits(individual, self.limits, weights):
                return individual
        raise RuntimeError(
            f"no random policy with {n_trees} tree(s) met {self.limits} in {self.max_attempts} "
            f"draws (depths {self.min_depth}..{self.max_depth}); lower max_depth or raise "
            f"max_nodes / max_complexity."
        )

    def __repr__(self) -> str:
        return (f"GrowInitializer(min_depth={self.min_depth}, max_depth={self.max_depth}, "
                f"max_nodes={self.limits.max_nodes}, "
                f"max_complexity={self.limits.max_complexity})")

