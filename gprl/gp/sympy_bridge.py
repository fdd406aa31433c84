"""Trees as sympy expressions and back, and the cheap sympy rewrites worth trying.

The sympy expression is the canonical form of a policy: :func:`tree_to_sympy` gives the
exact expression of a tree, :func:`sympy_to_tree` a tree of the primitive set computing an
expression (or None where the set has no exact form), and :func:`simplify_expression` a few
rewrites for auto-cancellation to check numerically.

The sympy form uses :func:`~gprl.expressions.functions.protected_division` (``pdiv``) for
``div`` and :class:`~gprl.expressions.functions.ite` for ``if_then_else``; the built-in node
names always get these forms, user primitives their ``Primitive.sympy``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy
from deap import gp

from gprl.expressions.formatting import format_expression
from gprl.expressions.functions import (
    ProtectedDivision,
    absolute,
    hyperbolic_tangent,
    is_boolean,
    ite,
    protected_division,
)
from gprl.expressions.names import variable_symbol
from gprl.gp.builtins import BUILTIN_PRIMITIVE_NAMES
from gprl.gp.folding import fold_constants
from gprl.gp.individual import tree_to_text
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import BOOLEAN_TERMINAL_NAMES
from gprl.gp.reference import division_epsilon_of

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = [
    "simplified_text",
    "simplify_expression",
    "sympy_to_tree",
    "tree_to_sympy",
]


# --------------------------------------------------------------------------- tree -> sympy


def _sympy_number(value: float) -> sympy.Expr:
    # Whole numbers become Integers so that 1.0*x is x and 2.0*x - 2*x cancels.
    if math.isfinite(value) and value == int(value) and abs(value) < 2**53:
        return sympy.Integer(int(value))
    return sympy.Float(value)


def _sympy_builders(epsilon: float) -> dict[str, Callable[..., Any]]:
    divide = protected_division(epsilon)
    return {
        "add": lambda a, b: a + b,
        "sub": lambda a, b: a - b,
        "mul": lambda a, b: a * b,
        "div": divide,
        "tanh": hyperbolic_tangent,
        "abs": absolute,
        "if_then_else": ite,
        "gt": sympy.StrictGreaterThan,
        "lt": sympy.StrictLessThan,
        "and_": sympy.And,
        "or_": sympy.Or,
    }


def tree_to_sympy(tree: Sequence[Any], primitive_set: PolicyPrimitiveSet, *,
                  memo: dict[str, sympy.Basic] | None = None) -> sympy.Expr:
    """Translate a tree into its exact sympy expression.

    sympy's automatic simplification applies (``x - x`` is ``0``, ``2*x + 3*x`` is ``5*x``);
    built-in nodes get the forms of :mod:`gprl.expressions.functions`, user primitives their
    ``Primitive.sympy``. A boolean root becomes ``ite(root, 1, 0)``.

    Args:
        memo: subtree strings to their expressions, filled as trees are translated, so
            subtrees shared between individuals (crossover copies them) are built once.
    """
    return _tree_to_sympy(tree, primitive_set, memo)


def simplified_text(tree: gp.PrimitiveTree, primitive_set: PolicyPrimitiveSet) -> str:
    """Front-format text of a tree's folded sympy form, e.g. for the hall of fame's
    ``to_expression``; trees with user primitives (no text form) print node for node."""
    try:
        return format_expression(tree_to_sympy(fold_constants(tree, primitive_set),
                                               primitive_set))
    except ValueError:
        return tree_to_text(tree, primitive_set)


def _tree_to_sympy(tree: Sequence[Any], primitive_set: PolicyPrimitiveSet,
                   memo: dict[str, sympy.Basic] | None) -> sympy.Expr:
    """Build the expression bottom-up; ``memo`` maps subtree strings to their expressions,
    so subtrees shared between individuals (crossover copies them) are built once."""
    builders = _sympy_builders(division_epsilon_of(primitive_set))
    builders.update({name: primitive.sympy for name, primitive in primitive_set.primitives.items()
                     if name not in BUILTIN_PRIMITIVE_NAMES})
    variables = set(primitive_set.variable_names)
    stack: list[tuple[str, Any]] = []
    for node in reversed(tree):
        if node.arity == 0:
            text = "" if memo is None else node.format()
            stack.append((text, _sympy_terminal(node, variables)))
            continue
        children = [stack.pop() for _ in range(node.arity)]
        text = "" if memo is None else node.format(*(child[0] for child in children))
        expr = None if memo is None else memo.get(text)
        if expr is None:
            if node.name not in builders:
                raise ValueError(f"node {node.name!r} is not a primitive of {primitive_set!r}.")
            expr = builders[node.name](*(child[1] for child in children))
            if memo is not None:
                memo[text] = expr
        stack.append((text, expr))
    if len(stack) != 1:
        raise ValueError(f"incomplete tree {[node.name for node in tree]}.")
    result = stack[0][1]
    return ite(result, sympy.S.One, sympy.S.Zero) if is_boolean(result) else result


def _sympy_terminal(node: Any, variables: set[str]) -> sympy.Basic:
    if isinstance(node, Constant):
        return _sympy_number(node.value)
    if node.name in BOOLEAN_TERMINAL_NAMES:
        return sympy.true if node.name == "true" else sympy.false
    if node.name in variables:
        return variable_symbol(node.name)
    value = node.value
    if isinstance(value, (bool, np.bool_)):
        return sympy.true if value else sympy.false
    if isinstance(value, (int, float, np.number)):
        return _sympy_number(float(value))
    raise ValueError(f"terminal {node.name!r} is not a variable, a constant or true/false.")


# --------------------------------------------------------------------------- sympy -> tree


class _Unmappable(Exception):
    """The expression uses something the primitive set cannot express exactly."""


class _TreeBuilder:
    def __init__(self, primitive_set: PolicyPrimitiveSet) -> None:
        self.primitive_set = primitive_set
        self.mapping = primitive_set.pset.mapping
        self.variables = set(primitive_set.variable_names)
        self.epsilon = division_epsilon_of(primitive_set)
        self.user = [
            (name, primitive) for name, primitive in primitive_set.primitives.items()
            if name not in BUILTIN_PRIMITIVE_NAMES and primitive.sympy is not None
        ]

    def node(self, name: str) -> Any:
        node = self.mapping.get(name)
        if node is None or node is Constant:
            raise _Unmappable(name)
        return node

    def has(self, name: str) -> bool:
        return name in self.mapping

    def constant(self, value: float) -> list[Any]:
        if self.mapping.get("z") is not Constant or not math.isfinite(value):
            raise _Unmappable(f"constant {value}")
        return [Constant(float(value))]

    def apply(self, name: str, *arguments: list[Any]) -> list[Any]:
        nodes = [self.node(name)]
        for argument in arguments:
            nodes.extend(argument)
        return nodes

    def balanced(self, name: str, items: list[list[Any]]) -> list[Any]:
        # A balanced fold keeps the height logarithmic in the number of terms.
        if len(items) == 1:
            return items[0]
        middle = len(items) // 2
        return self.apply(name, self.balanced(name, items[:middle]),
                          self.balanced(name, items[middle:]))

    # ---- float-valued expressions

    def number(self, expr: sympy.Expr) -> list[Any]:
        try:
            value = float(expr)
        except (TypeError, ValueError):
            raise _Unmappable(str(expr)) from None
        return self.constant(value)

    def real(self, expr: sympy.Basic) -> list[Any]:
        if is_boolean(expr):
            raise _Unmappable(f"boolean {expr} where a number is needed")
        if isinstance(expr, sympy.Symbol):
            if expr.name not in self.variables:
                raise _Unmappable(expr.name)
            return [self.mapping[expr.name]]
        if isinstance(expr, sympy.Number):
            return self.number(expr)
        if isinstance(expr, sympy.Add):
            return self.sum(expr.args)
        if isinstance(expr, sympy.Mul):
            return self.product(expr)
        if isinstance(expr, sympy.Pow):
            return self.power(expr)
        if isinstance(expr, ProtectedDivision):
            if expr.epsilon != self.epsilon:
                raise _Unmappable(f"pdiv with epsilon {expr.epsilon}")
            return self.apply("div", self.real(expr.args[0]), self.real(expr.args[1]))
        if isinstance(expr, ite):
            condition, if_true, if_false = expr.args
            return self.apply("if_then_else", self.boolean(condition), self.real(if_true),
                              self.real(if_false))
        if expr.is_number:
            try:
                return self.number(expr)
            except _Unmappable:
                pass
        if isinstance(expr, sympy.tanh):
            return self.apply("tanh", self.real(expr.args[0]))
        if isinstance(expr, sympy.Abs):
            return self.apply("abs", self.real(expr.args[0]))
        return self.user_primitive(expr)

    def user_primitive(self, expr: sympy.Basic) -> list[Any]:
        # A user primitive is recognised by rebuilding it from the same arguments.
        for name, primitive in self.user:
            if primitive.arity != len(expr.args):
                continue
            try:
                same = primitive.sympy(*expr.args) == expr
            except Exception:  # a user sympy form may reject these arguments
                continue
            if same:
                arguments = [self.boolean(argument) if type_ is bool else self.real(argument)
                             for argument, type_ in zip(expr.args, primitive.input_types)]
                return self.apply(name, *arguments)
        raise _Unmappable(type(expr).__name__)

    def negate(self, nodes: list[Any]) -> list[Any]:
        return self.apply("mul", self.constant(-1.0), nodes)

    def sum(self, terms: Sequence[sympy.Expr]) -> list[Any]:
        positive = [term for term in terms if not term.could_extract_minus_sign()]
        negative = [-term for term in terms if term.could_extract_minus_sign()]
        if not positive:
            positive, negative = [-negative[0]], negative[1:]
        total = self.balanced("add", [self.real(term) for term in positive])
        if not negative:
            return total
        subtracted = self.balanced("add", [self.real(term) for term in negative])
        if self.has("sub"):
            return self.apply("sub", total, subtracted)
        return self.apply("add", total, self.negate(subtracted))

    def product(self, expr: sympy.Mul) -> list[Any]:
        coefficient, rest = expr.as_coeff_Mul()  # any number, not only a rational
        factors = sympy.Mul.make_args(rest)
        items = []
        for factor in factors:
            if isinstance(factor, sympy.Pow):
                items.extend(self.power_factors(factor))
            else:
                items.append(self.real(factor))
        if coefficient != 1:
            items.insert(0, self.constant(float(coefficient)))
        return self.balanced("mul", items)

    def power_factors(self, expr: sympy.Pow) -> list[list[Any]]:
        exponent = expr.exp
        # x**-1 would need true division; the set's "/" is protected, so it has no exact form.
        if not (isinstance(exponent, sympy.Integer) and 1 <= int(exponent) <= 16):
            raise _Unmappable(str(expr))
        base = self.real(expr.base)
        return [base] * int(exponent)

    def power(self, expr: sympy.Pow) -> list[Any]:
        if expr.is_number:
            return self.number(expr)
        return self.balanced("mul", self.power_factors(expr))

    # ---- boolean expressions

    def boolean(self, expr: sympy.Basic) -> list[Any]:
        if expr is sympy.true or expr is sympy.false:
            return [self.node("true" if expr is sympy.true else "false")]
        if isinstance(expr, (sympy.StrictGreaterThan, sympy.StrictLessThan)):
            left, right = (self.real(argument) for argument in expr.args)
            name = "gt" if isinstance(expr, sympy.StrictGreaterThan) else "lt"
            if not self.has(name):  # a > b is exactly b < a
                name, left, right = ("lt" if name == "gt" else "gt"), right, left
            return self.apply(name, left, right)
        if isinstance(expr, (sympy.And, sympy.Or)):
            name = "and_" if isinstance(expr, sympy.And) else "or_"
            return self.balanced(name, [self.boolean(argument) for argument in expr.args])
        if not is_boolean(expr):
            raise _Unmappable(f"number {expr} where a boolean is needed")
        return self.user_primitive(expr)


def sympy_to_tree(expr: sympy.Basic, primitive_set: PolicyPrimitiveSet) -> gp.PrimitiveTree | None:
    """Build a typed tree of ``primitive_set`` computing ``expr``, or None if there is none.

    Integer powers become repeated ``mul``, sums and differences ``add``/``sub``, rational
    coefficients ``mul(z, ...)``, numbers constants ``z``. Anything without an exact form
    in the set returns None: true division by a variable (``x**-1``; the set's ``div`` is
    protected), ``>=``, ``sin`` without a ``sin`` primitive, a constant when the set has no
    ``z``.
    """
    builder = _TreeBuilder(primitive_set)
    try:
        nodes = builder.real(expr)
    except _Unmappable:
        return None
    return gp.PrimitiveTree(nodes)


# --------------------------------------------------------------------------- simplification

_MAX_EXPANDED_TERMS = 64


def _expanded_terms(expr: sympy.Basic) -> int:
    """Upper bound on the number of terms ``sympy.expand`` produces, to skip explosive cases."""
    if isinstance(expr, sympy.Add):
        return sum(_expanded_terms(argument) for argument in expr.args)
    if isinstance(expr, sympy.Mul):
        return math.prod(_expanded_terms(argument) for argument in expr.args)
    if isinstance(expr, sympy.Pow) and isinstance(expr.exp, sympy.Integer) and expr.exp > 0:
        return _expanded_terms(expr.base) ** min(int(expr.exp), 32)
    inner = [_expanded_terms(argument) for argument in expr.args]
    return max(inner, default=1)


def _cancel_self_division(expr: sympy.Basic) -> sympy.Basic:
    # pdiv(a, a) is 1 for every finite a (a/a, or 1 when |a| <= epsilon).
    return expr.replace(
        lambda e: isinstance(e, ProtectedDivision) and e.args[0] == e.args[1],
        lambda e: sympy.S.One,
    )


def simplify_expression(expr: sympy.Expr) -> list[sympy.Expr]:
    """Candidate rewrites of ``expr``: the expression itself, ``pdiv(a, a)`` as 1, and
    (where it stays small) the expanded form, also with common factors pulled out again.

    ``sympy.simplify`` is avoided: it is slow and may introduce forms (``sqrt``, ``>=``)
    the primitive set cannot express. Each candidate must still be checked numerically.
    """
    kinds = {type(node) for node in sympy.preorder_traversal(expr)}
    base = expr
    if any(issubclass(kind, ProtectedDivision) for kind in kinds):
        base = _cancel_self_division(expr)
    candidates = [expr] if base == expr else [expr, base]
    if sympy.Add not in kinds or sympy.Mul not in kinds:
        return candidates  # nothing to expand
    if _expanded_terms(base) <= _MAX_EXPANDED_TERMS:
        expanded = sympy.expand(base)
        if expanded != base:  # factor_terms is slow: only where expanding changed something
            for candidate in (expanded, sympy.factor_terms(expanded)):
                if candidate not in candidates:
                    candidates.append(candidate)
    return candidates
