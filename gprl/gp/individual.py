"""The policy genome: one typed tree per action dimension, plus safe text forms of trees.

A :class:`PolicyIndividual` is a list of ``deap.gp.PrimitiveTree`` (one per action) with a
:class:`PolicyFitness` (the model return, maximised). Copies made here never share
:class:`~gprl.gp.primitive.Constant` nodes with the original, so changing a copy's
constants cannot change the original.

Two text forms: DEAP's prefix form (``str(tree)``, e.g. ``add(theta, -1.5)``), which
:func:`tree_from_prefix_string` parses back without ``eval``; and the front-format infix
form (``theta + -1.5``) written by :func:`tree_to_text`.
"""

from __future__ import annotations

import math

import re
from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

from deap import base, gp

from gprl.gp.primitive import INFIX_PRECEDENCE, Constant

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = [
    "PolicyFitness",
    "PolicyIndividual",
    "check_tree",
    "fitness_value",
    "tree_from_prefix_string",
    "tree_identity",
    "tree_to_text",
]


class PolicyFitness(base.Fitness):
    """Fitness of a policy: its (model) return."""

    weights = (1.0,)  # maximise model return; complexity is kept by the hall of fame


class PolicyIndividual(list):
    """A policy genome: one ``PrimitiveTree`` per action dimension, with a fitness."""

    def __init__(self, trees: Iterable[gp.PrimitiveTree] = ()) -> None:
        super().__init__(trees)
        self.fitness = PolicyFitness()

    def copy(self, *, keep_fitness: bool = True) -> PolicyIndividual:  # type: ignore[override]
        """Return an independent copy: new trees, fresh constant nodes, copied fitness.

        Args:
            keep_fitness: keep the fitness values (for unchanged copies); else invalid.
        """
        clone = PolicyIndividual(copy_tree(tree) for tree in self)
        if keep_fitness and self.fitness.valid:
            clone.fitness.values = self.fitness.values
        return clone

    @property
    def tournament_key(self) -> float:
        """What a tournament compares (``deap.tools.selTournament(fit_attr=...)``): the
        fitness, with NaN below everything so that a broken policy never wins."""
        value = fitness_value(self)
        return -math.inf if math.isnan(value) else value

    def __deepcopy__(self, memo: dict) -> PolicyIndividual:
        return self.copy()

    def __repr__(self) -> str:
        fitness = self.fitness.values if self.fitness.valid else "invalid"
        return f"PolicyIndividual([{', '.join(str(t) for t in self)}], fitness={fitness})"


def copy_tree(tree: gp.PrimitiveTree) -> gp.PrimitiveTree:
    """Copy a tree; constant nodes are new objects, other (immutable, shared) nodes are reused."""
    return gp.PrimitiveTree([Constant(node.value) if type(node) is Constant else node for node in tree])


def tree_identity(tree: Sequence[Any]) -> tuple[str, ...]:
    """A hashable key that two trees share exactly when their prefix strings (``str(tree)``) are
    equal: the node names, constants by their bits (``-0.0`` and ``0.0`` differ, as their
    reprs do). Six times faster than ``str``, which DEAP builds recursively; the keys of
    caches and duplicate checks that see every tree of every generation."""
    return tuple([node.value.hex() if type(node) is Constant else node.name for node in tree])


def fitness_value(individual: PolicyIndividual) -> float:
    """The individual's scalar fitness (model return).

    Raises:
        ValueError: the individual has not been evaluated.
    """
    if not individual.fitness.valid:
        raise ValueError(f"individual {individual!r} has no fitness; evaluate it first "
                         f"(individual.fitness.values = (model_return,)).")
    return individual.fitness.values[0]


# ---------------------------------------------------------------------------------------
# Checking trees
# ---------------------------------------------------------------------------------------


def check_tree(tree: gp.PrimitiveTree, primitive_set: PolicyPrimitiveSet,
               output_type: type = float) -> None:
    """Check that ``tree`` is a complete, well-typed tree over ``primitive_set``.

    Raises:
        ValueError: a node of the wrong type, a node the set does not know, or an
            incomplete / over-complete tree.
    """
    expected = [output_type]
    for position, node in enumerate(tree):
        if not expected:
            raise ValueError(f"tree {tree} has extra nodes from position {position}.")
        type_ = expected.pop()
        known = isinstance(node, Constant) or primitive_set.pset.mapping.get(node.name) == node
        if not known:
            raise ValueError(f"node {node.name!r} at position {position} of {tree} is not in "
                             f"the primitive set {primitive_set!r}.")
        if node.ret is not type_:
            raise ValueError(f"node {node.name!r} at position {position} of {tree} returns "
                             f"{node.ret.__name__} where {type_.__name__} is needed.")
        if node.arity:
            expected.extend(reversed(node.args))
    if expected:
        raise ValueError(f"tree {tree} is incomplete: {len(expected)} argument(s) missing.")


# ---------------------------------------------------------------------------------------
# Prefix strings (DEAP's str(tree)) -> trees, without eval
# ---------------------------------------------------------------------------------------

_TOKEN = re.compile(
    r"\s*(?:(?P<number>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<punctuation>[(),]))"
)


def _tokenize(text: str) -> list[tuple[str, str, int]]:
    tokens, position = [], 0
    stripped_end = len(text.rstrip())
    while position < stripped_end:
        match = _TOKEN.match(text, position)
        if match is None or match.end() == position:
            raise ValueError(f"unexpected character {text[position:].lstrip()[:1]!r} at "
                             f"position {position} of {text!r}.")
        kind = match.lastgroup
        tokens.append((kind, match.group(kind), match.start(kind)))
        position = match.end()
    return tokens


def tree_from_prefix_string(text: str, primitive_set: PolicyPrimitiveSet,
                            output_type: type = float) -> gp.PrimitiveTree:
    """Parse DEAP's prefix form (``str(tree)``) back into a tree, without ``eval``.

    Constants are plain numbers (``add(theta, -1.5)``); ``True``/``False`` (or
    ``true``/``false``) are the boolean terminals; every other name must be a node of
    ``primitive_set``.

    Raises:
        ValueError: a syntax error, an unknown name, a wrong arity or a type mismatch; the
            message gives the position.
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}.")
    tokens = _tokenize(text)
    nodes: list[Any] = []
    cursor = _parse_node(tokens, 0, output_type, primitive_set, nodes, text)
    if cursor != len(tokens):
        raise ValueError(f"unexpected {tokens[cursor][1]!r} at position {tokens[cursor][2]} "
                         f"of {text!r}; the tree ended before it.")
    return gp.PrimitiveTree(nodes)


def _parse_node(tokens: list, cursor: int, type_: type, primitive_set: PolicyPrimitiveSet,
                nodes: list, text: str) -> int:
    if cursor >= len(tokens):
        raise ValueError(f"{text!r} ends early: a {type_.__name__} node is missing.")
    kind, value, position = tokens[cursor]
    where = f"at position {position} of {text!r}"
    if kind == "number":
        if type_ is not float:
            raise ValueError(f"number {value} {where} where a {type_.__name__} is needed.")
        nodes.append(Constant(float(value)))
        return cursor + 1
    if kind != "name":
        raise ValueError(f"unexpected {value!r} {where}; expected a node.")
    name = {"True": "true", "False": "false"}.get(value, value)
    node = primitive_set.pset.mapping.get(name)
    if node is None or node is Constant:
        hint = " (constants are written as numbers)" if node is Constant else ""
        raise ValueError(f"unknown node {value!r} {where}{hint}; the primitive set has "
                         f"{', '.join(primitive_set.pset.mapping)}.")
    if node.ret is not type_:
        raise ValueError(f"node {value!r} {where} returns {node.ret.__name__} where "
                         f"{type_.__name__} is needed.")
    nodes.append(node)
    cursor += 1
    if node.arity == 0:
        return cursor
    cursor = _expect(tokens, cursor, "(", text)
    for index, argument_type in enumerate(node.args):
        if index:
            cursor = _expect(tokens, cursor, ",", text)
        cursor = _parse_node(tokens, cursor, argument_type, primitive_set, nodes, text)
    return _expect(tokens, cursor, ")", text, f" ({name} takes {node.arity} arguments)")


def _expect(tokens: list, cursor: int, symbol: str, text: str, note: str = "") -> int:
    if cursor >= len(tokens) or tokens[cursor][1] != symbol:
        found = repr(tokens[cursor][1]) if cursor < len(tokens) else "the end"
        place = f" at position {tokens[cursor][2]}" if cursor < len(tokens) else ""
        raise ValueError(f"expected {symbol!r} but found {found}{place} of {text!r}{note}.")
    return cursor + 1


# ---------------------------------------------------------------------------------------
# Front-format infix text
# ---------------------------------------------------------------------------------------

_BUILTIN_SYMBOLS = {
    "add": ("+", True), "sub": ("-", True), "mul": ("*", True), "div": ("/", True),
    "gt": (">", True), "lt": ("<", True), "and_": ("and", True), "or_": ("or", True),
    "tanh": ("tanh", False), "abs": ("abs", False), "if_then_else": ("if", False),
}
_ATOM, _NEGATIVE_NUMBER = 7, 6


def tree_to_text(tree: gp.PrimitiveTree,
                 primitive_set: PolicyPrimitiveSet | None = None) -> str:
    """Write a tree in the front-format infix grammar (``theta + 0.5``, ``if(c, a, b)``).

    Parentheses are added exactly where the grammar's precedence and left-associativity
    would otherwise regroup the tree, so a front-format parser rebuilds the same tree.
    Constants are written as ``repr(float)``; user primitives as ``symbol(args)``.
    """
    symbols = dict(_BUILTIN_SYMBOLS)
    if primitive_set is not None:
        for name, primitive in primitive_set.primitives.items():
            symbols[name] = (primitive.symbol, primitive.infix)
    text, _ = _render(iter(tree), symbols)
    return text


def _render(nodes: Iterator[Any], symbols: dict) -> tuple[str, int]:
    """Render the subtree starting at the next node; return (text, precedence)."""
    node = next(nodes)
    if node.arity == 0:
        if isinstance(node, Constant):
            text = repr(node.value)
            return text, _NEGATIVE_NUMBER if text.startswith("-") else _ATOM
        if node.name in ("true", "false"):
            return ("True" if node.name == "true" else "False"), _ATOM
        return str(node.value), _ATOM
    children = [_render(nodes, symbols) for _ in range(node.arity)]
    symbol, infix = symbols.get(node.name, (node.name, False))
    if not infix:
        return f"{symbol}({', '.join(text for text, _ in children)})", _ATOM
    precedence = INFIX_PRECEDENCE[symbol]
    (left, left_precedence), (right, right_precedence) = children
    if left_precedence < precedence:
        left = f"({left})"
    if right_precedence <= precedence:  # a - (b - c) must keep its parentheses
        right = f"({right})"
    return f"{left} {symbol} {right}", precedence
