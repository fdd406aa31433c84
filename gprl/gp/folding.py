"""Constant folding: variable-free subtrees become their value, neutral operations go.

GP trees grow constant subtrees (``mul(2.0, 3.0)``, ``if(gt(1, 2), a, b)``) and neutral
operations (``x*1``, ``x + 0``). Folding them is exact by construction: a constant subtree
is evaluated with the same float64 functions the tree runs (those of
:mod:`gprl.gp.reference`), and each identity used holds for every input, nan and inf
included. Policies are folded before they are shown or simplified further.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from deap import gp

from gprl.gp.primitive import Constant
from gprl.gp.reference import (
    division_epsilon_of,
    evaluate_nodes,
    function_table,
    is_variable_node,
)

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = ["fold_constants"]


class _Node:
    """A tree node with its children, for rewriting bottom-up (``PrimitiveTree`` is flat)."""

    __slots__ = ("node", "children")

    def __init__(self, node: Any, children: list[_Node]) -> None:
        self.node = node
        self.children = children

    def flatten(self, out: list[Any]) -> list[Any]:
        out.append(self.node)
        for child in self.children:
            child.flatten(out)
        return out

    def signature(self) -> tuple:
        value = self.node.value if self.node.arity == 0 else None
        return (self.node.name, value, tuple(child.signature() for child in self.children))


def _nest(tree: Sequence[Any]) -> _Node:
    stack: list[_Node] = []
    for node in reversed(tree):
        children = [stack.pop() for _ in range(node.arity)]
        stack.append(_Node(node, children))
    if len(stack) != 1:
        raise ValueError(f"incomplete tree {[node.name for node in tree]}.")
    return stack[0]


# --------------------------------------------------------------------------- constant folding


def fold_constants(tree: gp.PrimitiveTree, primitive_set: PolicyPrimitiveSet) -> gp.PrimitiveTree:
    """Replace variable-free subtrees by their value and drop neutral operations.

    Exact by construction: a constant subtree is evaluated with the same float64 functions
    the tree runs, and the identities used (``if(True, a, b) = a``, ``if(c, a, a) = a``,
    ``x*1 = x``, ``x + 0 = x``, ``x/1 = x``, ``and``/``or`` with True/False) hold for every
    input, nan and inf included. A constant that would be non-finite is left unfolded.
    """
    folder = _Folder(primitive_set)
    return gp.PrimitiveTree(folder.fold(_nest(tree)).flatten([]))


class _Folder:
    def __init__(self, primitive_set: PolicyPrimitiveSet) -> None:
        self.primitive_set = primitive_set
        self.functions = function_table(primitive_set)
        self.variable_index = {name: i for i, name in enumerate(primitive_set.variable_names)}
        self.mapping = primitive_set.pset.mapping
        self.has_constants = self.mapping.get("z") is Constant
        self.epsilon = division_epsilon_of(primitive_set)
        self.zeros = np.zeros((1, len(self.variable_index)))

    def fold(self, subtree: _Node) -> _Node:
        return self.fold_with_flag(subtree)[0]

    def fold_with_flag(self, subtree: _Node) -> tuple[_Node, bool]:
        """Fold bottom-up; also say whether the result still contains a variable."""
        node = subtree.node
        if node.arity == 0:
            return subtree, is_variable_node(node, self.variable_index)
        children, has_variable = [], False
        for child in subtree.children:
            folded_child, child_has_variable = self.fold_with_flag(child)
            children.append(folded_child)
            has_variable = has_variable or child_has_variable
        folded = _Node(node, children)
        if not has_variable:
            constant = self.constant_node(folded)
            if constant is not None:
                return constant, False
        simpler = self.neutral(folded)
        return simpler, (has_variable if simpler is folded else self.has_variable(simpler))

    def has_variable(self, subtree: _Node) -> bool:
        if subtree.node.arity == 0:
            return is_variable_node(subtree.node, self.variable_index)
        return any(self.has_variable(child) for child in subtree.children)

    def constant_node(self, subtree: _Node) -> _Node | None:
        value = evaluate_nodes(subtree.flatten([]), self.functions, self.variable_index,
                               self.zeros)[0]
        if subtree.node.ret is bool:
            name = "true" if value else "false"
            terminal = self.mapping.get(name)
            return None if terminal is None else _Node(terminal, [])
        if not self.has_constants or not math.isfinite(value):
            return None
        return _Node(Constant(float(value)), [])

    def neutral(self, subtree: _Node) -> _Node:
        name, children = subtree.node.name, subtree.children
        if name == "if_then_else":
            condition = children[0].node.name
            if condition == "true" and children[0].node.arity == 0:
                return children[1]
            if condition == "false" and children[0].node.arity == 0:
                return children[2]
            if children[1].signature() == children[2].signature():
                return children[1]
        elif name in ("and_", "or_"):
            absorbing, neutral = ("false", "true") if name == "and_" else ("true", "false")
            for index, child in enumerate(children):
                if child.node.arity == 0 and child.node.name == absorbing:
                    return child
                if child.node.arity == 0 and child.node.name == neutral:
                    return children[1 - index]
        elif name in ("add", "sub", "mul", "div"):
            return self.neutral_arithmetic(subtree)
        return subtree

    def neutral_arithmetic(self, subtree: _Node) -> _Node:
        name, children = subtree.node.name, subtree.children
        values = [child.node.value if isinstance(child.node, Constant) else None
                  for child in children]
        left, right = values
        if name == "add" and (left == 0 or right == 0):
            return children[1] if left == 0 else children[0]
        if name == "sub" and right == 0:
            return children[0]
        if name == "mul" and (left == 1 or right == 1):
            return children[1] if left == 1 else children[0]
        if name == "div" and right is not None:
            if abs(right) <= self.epsilon:
                return _Node(Constant(1.0), [])  # protected division gives 1 whatever a is
            if right == 1 and self.epsilon < 1:
                return children[0]
        return subtree
