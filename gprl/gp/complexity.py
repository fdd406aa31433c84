"""Complexity of a policy: a weighted node count (Eureqa-style, the paper's table), and limits.

The weights are keyed by the names ``front.json`` uses (``"+"``, ``"if"``, ``"variable"``…)
rather than by DEAP node names, so the table written next to a front is the table that
produced it. User primitives are keyed by their node name. :class:`TreeLimits` bounds depth,
size and complexity; every operator's output respects it (bloat control).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from deap import gp

from gprl.expressions import node_counts
from gprl.gp.primitive import Constant

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = [
    "DEFAULT_COMPLEXITY_WEIGHTS",
    "NODE_WEIGHT_KEYS",
    "ComplexityWeights",
    "TreeLimits",
    "as_complexity_weights",
    "individual_complexity",
    "node_weight_key",
    "text_complexity",
    "tree_complexity",
    "within_limits",
]

#: The paper's table (Hein, Udluft & Runkler 2018), plus the boolean terminals.
DEFAULT_COMPLEXITY_WEIGHTS: dict[str, int] = {
    "variable": 1, "constant": 1, "+": 1, "-": 1, "*": 1, "/": 2,
    "and": 4, "or": 4, "tanh": 4, "abs": 4, "if": 5, ">": 4, "<": 4,
    "true": 1, "false": 1,
}

#: DEAP node name -> weight key, for the built-in nodes.
NODE_WEIGHT_KEYS = {
    "add": "+", "sub": "-", "mul": "*", "div": "/", "and_": "and", "or_": "or",
    "tanh": "tanh", "abs": "abs", "if_then_else": "if", "gt": ">", "lt": "<",
    "true": "true", "false": "false",
}


def node_weight_key(node: Any) -> str:
    """The complexity-table key of a tree node (``"variable"`` for every state variable)."""
    if isinstance(node, Constant):
        return "constant"
    key = NODE_WEIGHT_KEYS.get(node.name)
    if key is not None:
        return key
    return "variable" if node.arity == 0 else node.name


class ComplexityWeights(Mapping[str, float]):
    """An immutable table of complexity weights, defaults from the paper.

    Args:
        weights: overrides / additions, e.g. ``{">": 2, "sin": 3}``.
        default: weight of any key not in the table (``None``: a missing key is an error,
            so a typo in a user primitive's name is not silently weighted).

    Raises:
        ValueError: a weight that is not a positive finite number.
    """

    def __init__(self, weights: Mapping[str, float] | None = None, *,
                 default: float | None = None) -> None:
        table: dict[str, float] = dict(DEFAULT_COMPLEXITY_WEIGHTS)
        for key, value in dict(weights or {}).items():
            table[str(key)] = _checked_weight(key, value)
        self._weights = table
        self.default = None if default is None else _checked_weight("default", default)
        # Weight by (node name, arity): a search weighs about 600,000 nodes a generation, and
        # a name with its arity fixes the weight key (variables may not be called "z", the
        # constants' name, nor any other key of the table).
        self._node_weights: dict[tuple[str, int], float] = {}

    @classmethod
    def node_count(cls) -> ComplexityWeights:
        """Every node weighs 1: complexity is the number of nodes."""
        return cls({key: 1 for key in DEFAULT_COMPLEXITY_WEIGHTS}, default=1)

    @classmethod
    def for_primitive_set(cls, primitive_set: PolicyPrimitiveSet,
                          weights: Mapping[str, float] | None = None) -> ComplexityWeights:
        """The default table plus each user primitive's own ``complexity``, then ``weights``."""
        table = {
            node_weight_key_for_name(name): primitive.complexity
            for name, primitive in primitive_set.primitives.items()
            if name not in NODE_WEIGHT_KEYS
        }
        table.update(weights or {})
        return cls(table)

    def updated(self, weights: Mapping[str, float]) -> ComplexityWeights:
        """A copy with some weights changed or added."""
        return ComplexityWeights({**self._weights, **dict(weights)}, default=self.default)

    def __getitem__(self, key: str) -> float:
        try:
            return self._weights[key]
        except KeyError:
            if self.default is not None:
                return self.default
            raise KeyError(key) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._weights)

    def __len__(self) -> int:
        return len(self._weights)

    def weight(self, node: Any) -> float:
        """Weight of one tree node.

        Raises:
            ValueError: no weight for the node's key and no ``default``.
        """
        key = node_weight_key(node)
        try:
            return self[key]
        except KeyError:
            raise ValueError(
                f"no complexity weight for node {key!r}; pass ComplexityWeights({{{key!r}: 1}})"
                f" or use ComplexityWeights.for_primitive_set(primitive_set)."
            ) from None

    def to_front_format(self) -> dict[str, float]:
        """The dict written as ``complexity_weights`` in ``front.json``."""
        return dict(self._weights)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ComplexityWeights):
            return NotImplemented
        return self._weights == other._weights and self.default == other.default

    def __hash__(self) -> int:
        return hash((tuple(sorted(self._weights.items())), self.default))

    def __repr__(self) -> str:
        changed = {k: v for k, v in self._weights.items()
                   if DEFAULT_COMPLEXITY_WEIGHTS.get(k) != v}
        default = "" if self.default is None else f", default={self.default}"
        return f"ComplexityWeights({changed}{default})"


def node_weight_key_for_name(name: str) -> str:
    """The weight key of a function node name (user primitives: the name itself)."""
    return NODE_WEIGHT_KEYS.get(name, name)


def _checked_weight(key: object, value: object) -> float:
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or value <= 0):
        raise ValueError(f"complexity weight for {key!r} must be a positive finite number, "
                         f"got {value!r}.")
    return value


DEFAULT_WEIGHTS = ComplexityWeights()


def as_complexity_weights(weights: Mapping[str, float] | None) -> ComplexityWeights:
    """Accept ``None`` (the paper's table), a ``ComplexityWeights`` or a plain mapping."""
    if weights is None:
        return DEFAULT_WEIGHTS
    if isinstance(weights, ComplexityWeights):
        return weights
    if isinstance(weights, Mapping):
        return ComplexityWeights(weights)
    raise TypeError(f"complexity weights must be a mapping such as ComplexityWeights(), got "
                    f"{type(weights).__name__} {weights!r}.")


def text_complexity(texts: Sequence[str], variables: Sequence[str],
                    weights: Mapping[str, float] | None = None) -> float:
    """The complexity of expressions exactly as printed: their front-format nodes, weighed.

    A front lists this for every entry, so the complexity an expert reads next to an
    equation is the equation's own, not that of the (unsimplified) tree it came from.
    """
    table = as_complexity_weights(weights)
    total: float = 0
    for text in texts:
        for key, count in node_counts(text, variables).items():
            total += table[key] * count
    return total


def tree_complexity(tree: gp.PrimitiveTree,
                    weights: Mapping[str, float] | None = None) -> float:
    """Sum of the node weights of one tree (paper's table by default)."""
    table = as_complexity_weights(weights)
    known = table._node_weights
    total: float = 0
    for node in tree:
        weight = known.get((node.name, node.arity))
        if weight is None:
            weight = known[node.name, node.arity] = table.weight(node)
        total += weight
    return total


def individual_complexity(individual: Iterable[gp.PrimitiveTree],
                          weights: Mapping[str, float] | None = None) -> float:
    """Complexity of a policy: the sum over its action trees."""
    table = as_complexity_weights(weights)
    return sum(tree_complexity(tree, table) for tree in individual)


@dataclass(frozen=True)
class TreeLimits:
    """Size limits every operator's output must respect (the paper's bloat control).

    Attributes:
        max_depth: height of each action tree (a single node has depth 0).
        max_nodes: nodes of the whole policy, summed over its action trees.
        max_complexity: complexity of the whole policy (as reported on the Pareto front).
    """

    max_depth: int = 5
    max_nodes: int = 100
    max_complexity: float = 100

    def __post_init__(self) -> None:
        for field_name in ("max_depth", "max_nodes"):
            value = getattr(self, field_name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (
                    0 if field_name == "max_depth" else 1):
                raise ValueError(f"{field_name} must be an int >= "
                                 f"{0 if field_name == 'max_depth' else 1}, got {value!r}.")
        if isinstance(self.max_complexity, bool) or not isinstance(
                self.max_complexity, (int, float)) or not self.max_complexity > 0:
            raise ValueError(f"max_complexity must be a positive number, "
                             f"got {self.max_complexity!r}.")


def within_limits(individual: Iterable[gp.PrimitiveTree], limits: TreeLimits,
                  weights: Mapping[str, float] | None = None) -> bool:
    """Whether a policy respects ``limits`` (depth per tree; nodes and complexity in total)."""
    trees = list(individual)
    if any(tree.height > limits.max_depth for tree in trees):
        return False
    if sum(len(tree) for tree in trees) > limits.max_nodes:
        return False
    return individual_complexity(trees, weights) <= limits.max_complexity
