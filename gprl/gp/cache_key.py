"""Fitness-cache keys: a canonical string of what an individual computes.

Populations are full of trees that compute the same thing in different ways (``add(x, y)``
and ``add(y, x)``, ``sub(mul(2, x), x)`` and ``x``); giving them one key lets them share one
fitness evaluation. Sympy is too slow for this (about 1 ms a tree), so the key comes from a
small normal form: constants folded, sums and products as polynomials over canonical atoms
(variables, ``tanh``, ``abs``, ``div``, ``if``, user primitives), with sorted arguments.

:class:`SimplifiedKey` remembers the key of every tree string it has seen; the caller owns
it (a search makes one per run), so no memo outlives the run that filled it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from gprl.gp.builtins import BUILTIN_PRIMITIVE_NAMES
from gprl.gp.individual import tree_identity
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import BOOLEAN_TERMINAL_NAMES
from gprl.gp.reference import division_epsilon_of

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = ["SimplifiedKey", "simplified_key"]

DEFAULT_MEMO_SIZE = 200_000


class SimplifiedKey:
    """The fitness-cache key of an individual, remembering the key of each tree string.

    Trees that are equal as expressions get equal keys: ``add(x, y)`` and ``add(y, x)``,
    ``sub(mul(2, x), x)`` and ``x``, ``if(True, a, b)`` and ``a``, ``mul(add(x, 1), x)`` and
    ``add(mul(x, x), x)``. Equal keys mean equal outputs up to float rounding (for finite
    intermediate values). An individual's key joins its trees' keys with ``" | "``.

    Make one per search and pass it as the fitness function's ``cache_key``; calling it on
    an individual (a list of trees) returns the key.

    Args:
        primitive_set: the set the trees come from (its variables, user primitives and
            division epsilon); None for the built-in nodes with the default epsilon.
        memo_size: how many tree keys to remember; the memo is emptied when it grows past
            this, so a long run keeps a bounded memory.
    """

    def __init__(self, primitive_set: PolicyPrimitiveSet | None = None, *,
                 memo_size: int = DEFAULT_MEMO_SIZE) -> None:
        if isinstance(memo_size, bool) or not isinstance(memo_size, int) or memo_size < 0:
            raise ValueError(f"memo_size must be an int >= 0, got {memo_size!r}.")
        self.primitive_set = primitive_set
        self.memo_size = memo_size
        self._memo: dict[tuple[tuple, tuple[str, ...]], str] = {}

    def __repr__(self) -> str:
        return (f"SimplifiedKey({self.primitive_set!r}, memo_size={self.memo_size}) "
                f"remembering {len(self._memo)} trees")

    def __getstate__(self) -> dict[str, Any]:
        # The memo is a cache: a copy sent to another process starts empty.
        return {**self.__dict__, "_memo": {}}

    def __call__(self, individual: Iterable[Sequence[Any]]) -> str:
        """Return the key of ``individual``, a list of trees (one per action)."""
        primitive_set = self.primitive_set
        epsilon = division_epsilon_of(primitive_set)
        # The set may gain primitives after this object is made, so they are part of the key.
        context = (epsilon,) if primitive_set is None else (
            epsilon, tuple(primitive_set.variable_names), tuple(primitive_set.primitives))
        if len(self._memo) > self.memo_size:
            self._memo.clear()
        builder: _KeyBuilder | None = None
        parts = []
        for tree in individual:
            cache_key = (context, tree_identity(tree))
            key = self._memo.get(cache_key)
            if key is None:
                builder = builder or _KeyBuilder(primitive_set, epsilon)
                try:
                    key = builder.key(tree)
                except (TypeError, ValueError, KeyError):
                    key = str(tree)  # still a correct key, just not merged with equivalent trees
                self._memo[cache_key] = key
            parts.append(key)
        return " | ".join(parts)


def simplified_key(individual: Iterable[Sequence[Any]],
                   primitive_set: PolicyPrimitiveSet | None = None) -> str:
    """The key :class:`SimplifiedKey` gives ``individual``, computed afresh, without a memo.

    For one-off keys; a search that keys every individual of every generation should keep
    one :class:`SimplifiedKey`, which remembers the trees it has seen.
    """
    return SimplifiedKey(primitive_set, memo_size=0)(individual)


_Monomial = tuple[tuple[str, int], ...]
_Polynomial = dict[_Monomial, float]
_MAX_PRODUCT_TERMS = 32


class _KeyBuilder:
    """Normal form for keys: float values are polynomials, booleans canonical strings."""

    def __init__(self, primitive_set: PolicyPrimitiveSet | None, epsilon: float) -> None:
        self.epsilon = epsilon
        self.variables = None if primitive_set is None else set(primitive_set.variable_names)
        self.user = {} if primitive_set is None else {
            name: primitive for name, primitive in primitive_set.primitives.items()
            if name not in BUILTIN_PRIMITIVE_NAMES
        }

    def key(self, tree: Sequence[Any]) -> str:
        stack: list[Any] = []
        with np.errstate(all="ignore"):
            for node in reversed(tree):
                arguments = [stack.pop() for _ in range(node.arity)]
                stack.append(self.node(node, arguments))
        if len(stack) != 1:
            raise ValueError(f"incomplete tree {[node.name for node in tree]}.")
        result = stack[0]
        return result if isinstance(result, str) else _polynomial_key(result)

    def node(self, node: Any, arguments: list[Any]) -> Any:
        name = node.name
        if node.arity == 0:
            return self.terminal(node)
        if name == "add":
            return _add(arguments[0], arguments[1])
        if name == "sub":
            return _add(arguments[0], _scale(arguments[1], -1.0))
        if name == "mul":
            return _multiply(arguments[0], arguments[1])
        if name == "div":
            return self.divide(*arguments)
        if name in ("tanh", "abs"):
            return self.odd_or_even(name, arguments[0])
        if name == "if_then_else":
            condition, if_true, if_false = arguments
            condition = _polynomial_key(condition)
            if condition in ("True", "False"):
                return if_true if condition == "True" else if_false
            true_key, false_key = _polynomial_key(if_true), _polynomial_key(if_false)
            if true_key == false_key:
                return if_true
            return _atom(f"if({condition},{true_key},{false_key})")
        if name in ("gt", "lt"):
            left, right = arguments if name == "gt" else arguments[::-1]
            difference = _add(left, _scale(right, -1.0))  # a > b exactly when a - b > 0
            constant = _constant(difference)
            if constant is not None:
                return "True" if constant > 0 else "False"
            return f"gt({_polynomial_key(difference)})"
        if name in ("and_", "or_"):
            absorbing, neutral = ("False", "True") if name == "and_" else ("True", "False")
            first, second = (_polynomial_key(argument) for argument in arguments)
            if absorbing in (first, second):
                return absorbing
            if first == neutral or first == second:
                return second
            if second == neutral:
                return first
            return f"{name}({','.join(sorted((first, second)))})"
        return self.user_primitive(node, arguments)

    def terminal(self, node: Any) -> Any:
        if isinstance(node, Constant):
            return _number(node.value)
        if node.name in BOOLEAN_TERMINAL_NAMES:
            return "True" if node.name == "true" else "False"
        value = node.value
        if isinstance(value, (bool, np.bool_)):
            return "True" if value else "False"
        if isinstance(value, (int, float, np.number)):
            return _number(float(value))
        if self.variables is None or node.name in self.variables:
            return _atom(node.name)
        raise ValueError(f"terminal {node.name!r} is not a variable, a constant or true/false.")

    def divide(self, numerator: _Polynomial, denominator: _Polynomial) -> _Polynomial:
        constant = _constant(denominator)
        if constant is not None:  # |nan| > epsilon is false, so nan gives 1 as well
            return _scale(numerator, 1.0 / constant) if abs(constant) > self.epsilon \
                else _number(1.0)
        numerator_key, denominator_key = _polynomial_key(numerator), _polynomial_key(denominator)
        if numerator_key == denominator_key:
            return _number(1.0)  # a/a, or 1 when |a| <= epsilon
        return _atom(f"div({numerator_key},{denominator_key})")

    def odd_or_even(self, name: str, argument: _Polynomial) -> _Polynomial:
        constant = _constant(argument)
        if constant is not None:
            return _number(float(np.tanh(constant) if name == "tanh" else abs(constant)))
        (lead_monomial, lead), = [(m, argument[m]) for m in (min(argument),)]
        if name == "abs" and len(argument) == 1 and len(lead_monomial) == 1 \
                and lead_monomial[0][0].startswith("abs(") and lead_monomial[0][1] == 1:
            return _scale(argument, abs(lead))  # abs(c*abs(p)) = |c|*abs(p)
        # tanh(-p) = -tanh(p) and abs(-p) = abs(p): write the argument with a positive lead.
        negative = lead < 0
        inner = _scale(argument, -1.0) if negative else argument
        result = _atom(f"{name}({_polynomial_key(inner)})")
        return _scale(result, -1.0) if negative and name == "tanh" else result

    def user_primitive(self, node: Any, arguments: list[Any]) -> Any:
        primitive = self.user.get(node.name)
        constants = [_constant_value(argument) for argument in arguments]
        if primitive is not None and all(value is not None for value in constants):
            value = np.asarray(primitive.numpy(*(np.array([c]) for c in constants)))
            value = value.reshape(-1)[0]
            if primitive.output_type is bool:
                return "True" if value else "False"
            return _number(float(value))
        text = f"{node.name}({','.join(_polynomial_key(argument) for argument in arguments)})"
        if primitive is not None and primitive.output_type is bool:
            return text
        return _atom(text)


def _constant_value(value: Any) -> bool | float | None:
    if isinstance(value, str):
        return {"True": True, "False": False}.get(value)
    return _constant(value)


def _number(value: float) -> _Polynomial:
    return {(): value} if value != 0 else {}


def _atom(key: str) -> _Polynomial:
    return {((key, 1),): 1.0}


def _constant(polynomial: _Polynomial) -> float | None:
    if not polynomial:
        return 0.0
    if len(polynomial) == 1 and () in polynomial:
        return polynomial[()]
    return None


def _add(left: _Polynomial, right: _Polynomial) -> _Polynomial:
    result = dict(left)
    for monomial, coefficient in right.items():
        total = result.get(monomial, 0.0) + coefficient
        if total == 0:
            result.pop(monomial, None)
        else:
            result[monomial] = total
    return result


def _scale(polynomial: _Polynomial, factor: float) -> _Polynomial:
    if factor == 0:
        return {}
    return {monomial: coefficient * factor for monomial, coefficient in polynomial.items()}


def _multiply(left: _Polynomial, right: _Polynomial) -> _Polynomial:
    for one, other in ((left, right), (right, left)):
        constant = _constant(one)
        if constant is not None:
            return _scale(other, constant)
    if len(left) * len(right) > _MAX_PRODUCT_TERMS:  # keep expansion cheap: an opaque atom
        keys = sorted((_polynomial_key(left), _polynomial_key(right)))
        return _atom(f"mul({keys[0]},{keys[1]})")
    result: _Polynomial = {}
    for left_monomial, left_coefficient in left.items():
        for right_monomial, right_coefficient in right.items():
            monomial = _monomial_product(left_monomial, right_monomial)
            result = _add(result, {monomial: left_coefficient * right_coefficient})
    return result


def _monomial_product(left: _Monomial, right: _Monomial) -> _Monomial:
    powers = dict(left)
    for atom, power in right:
        powers[atom] = powers.get(atom, 0) + power
    return tuple(sorted(powers.items()))


def _polynomial_key(polynomial: Any) -> str:
    if isinstance(polynomial, str):
        return polynomial
    if not polynomial:
        return "0"
    terms = []
    for monomial in sorted(polynomial):
        factors = "*".join(atom if power == 1 else f"{atom}^{power}" for atom, power in monomial)
        terms.append(f"{polynomial[monomial]!r}*{factors or '1'}")
    return "+".join(terms)

