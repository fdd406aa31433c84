"""The sympy functions of the policy language, with the exact semantics of the tree nodes.

Every form of a policy (tree, text, sympy, numpy, torch) must agree to the last bit on what
``a / b`` and ``if(c, a, b)`` mean, so the sympy forms of those nodes are custom functions
rather than sympy's own: :func:`protected_division` (``pdiv``; ``a / b`` in the text) and
:class:`ite` (``if(c, a, b)``). :func:`hyperbolic_tangent` and :func:`absolute` build
``tanh`` and ``abs`` in one canonical form, so an expression prints and parses back to
itself however it was built.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import sympy
from sympy.core.evalf import prec_to_dps
from sympy.core.logic import fuzzy_and

__all__ = [
    "DEFAULT_DIVISION_EPSILON",
    "ProtectedDivision",
    "absolute",
    "hyperbolic_tangent",
    "is_boolean",
    "ite",
    "pdiv",
    "protected_division",
]

DEFAULT_DIVISION_EPSILON = 1e-6


def is_boolean(expr: object) -> bool:
    """Whether a sympy object is boolean-valued (a comparison, And, Or, True, False).

    ``isinstance(expr, Boolean)`` is not enough: sympy symbols are both booleans and numbers.
    """
    return isinstance(expr, sympy.logic.boolalg.Boolean) and not isinstance(expr, sympy.Expr)


class ProtectedDivision(sympy.Function):
    """``a / b`` where ``|b| > epsilon``, else 1: division that never produces inf or nan.

    Use :func:`protected_division` to get the class for an epsilon; instances print as
    ``pdiv(a, b)``. A numeric denominator is resolved at construction, so ``pdiv(x, 2)`` is
    the exact ``x/2`` and ``pdiv(x, 0)`` is ``1``; ``pdiv(x, x)`` is ``1`` for any ``x``.
    """

    nargs = 2
    epsilon: float = DEFAULT_DIVISION_EPSILON

    @classmethod
    def _resolve(cls, numerator: sympy.Expr, denominator: sympy.Expr) -> sympy.Expr | None:
        """Sympy's construction hook (``eval``): the value, or None to stay unevaluated."""
        if is_boolean(numerator) or is_boolean(denominator):
            raise TypeError(
                f"pdiv takes numbers, got ({numerator}, {denominator}); convert booleans "
                "with ite(condition, 1, 0)."
            )
        if not denominator.is_number:
            # x / x is 1 where |x| > epsilon and 1 (the protected value) elsewhere.
            return sympy.S.One if numerator == denominator else None
        if denominator is sympy.S.NaN:
            return sympy.S.One  # |nan| > epsilon is false, as in numpy
        try:
            magnitude = abs(float(denominator))
        except TypeError:  # complex infinity, or a number sympy cannot evaluate
            return None
        return numerator / denominator if magnitude > cls.epsilon else sympy.S.One

    eval = _resolve  # assigned, not defined, so no text search mistakes it for Python's eval

    def _eval_evalf(self, prec: int) -> sympy.Expr | None:
        numerator, denominator = (argument.evalf(prec_to_dps(prec)) for argument in self.args)
        if not isinstance(denominator, sympy.Number):
            return None
        return type(self)(numerator, denominator)

    def _eval_is_real(self) -> bool | None:
        return fuzzy_and(argument.is_real for argument in self.args)

    def _eval_is_finite(self) -> bool | None:
        return fuzzy_and(argument.is_finite for argument in self.args)

    def _latex(self, printer: Any) -> str:
        numerator, denominator = (printer._print(argument) for argument in self.args)
        return rf"\frac{{{numerator}}}{{{denominator}}}"

    def __reduce_ex__(self, protocol: int) -> tuple[Any, ...]:
        # The class is made per epsilon at run time, so pickle by (epsilon, args).
        return (_rebuild_protected_division, (self.epsilon, self.args))


def protected_division(epsilon: float = DEFAULT_DIVISION_EPSILON) -> type[ProtectedDivision]:
    """Return the sympy function ``pdiv`` for protected division with this epsilon.

    One class per epsilon keeps the threshold inside the expression, so numeric folding,
    printing and the numpy/torch forms all agree with the tree it came from. The same
    epsilon always gives the same class, so expressions compare equal.
    """
    if isinstance(epsilon, bool) or not isinstance(epsilon, (int, float)):
        raise TypeError(f"division_epsilon must be a number, got {epsilon!r}.")
    if not 0 <= float(epsilon) < float("inf"):
        raise ValueError(f"division_epsilon must be a finite number >= 0, got {epsilon!r}.")
    return _protected_division_class(float(epsilon))


@lru_cache(maxsize=None)
def _protected_division_class(epsilon: float) -> type[ProtectedDivision]:
    return type("pdiv", (ProtectedDivision,), {"epsilon": epsilon, "__module__": __name__})


def _rebuild_protected_division(epsilon: float, arguments: tuple[Any, ...]) -> sympy.Expr:
    return protected_division(epsilon)(*arguments)


pdiv = protected_division(DEFAULT_DIVISION_EPSILON)
pdiv.__qualname__ = "pdiv"


class ite(sympy.Function):  # noqa: N801 - named like the printed form ite(c, a, b)
    """``if_true`` where ``condition`` holds, else ``if_false`` (the text form ``if(c, a, b)``).

    A custom function rather than ``Piecewise`` keeps the structure predictable: sympy never
    rewrites the condition, so the expression maps back to an ``if_then_else`` node one to one.
    """

    nargs = 3

    @classmethod
    def _resolve(
        cls, condition: sympy.Basic, if_true: sympy.Expr, if_false: sympy.Expr
    ) -> sympy.Expr | None:
        """Sympy's construction hook (``eval``): a branch, or None to stay unevaluated."""
        if not is_boolean(condition):
            raise TypeError(
                f"ite needs a boolean condition (a comparison, and, or, True, False), "
                f"got {condition}."
            )
        if condition is sympy.true:
            return if_true
        if condition is sympy.false:
            return if_false
        if if_true == if_false:
            return if_true
        return None

    eval = _resolve

    def _eval_evalf(self, prec: int) -> sympy.Expr | None:
        condition = self.args[0].evalf(prec_to_dps(prec))
        if condition is sympy.true or condition is sympy.false:
            branch = self.args[1] if condition is sympy.true else self.args[2]
            return branch.evalf(prec_to_dps(prec))
        return None

    def _eval_is_real(self) -> bool | None:
        return fuzzy_and(argument.is_real for argument in self.args[1:])

    def _eval_is_finite(self) -> bool | None:
        return fuzzy_and(argument.is_finite for argument in self.args[1:])

    def _latex(self, printer: Any) -> str:
        condition, if_true, if_false = (printer._print(argument) for argument in self.args)
        return (
            rf"\begin{{cases}} {if_true} & \text{{if }} {condition} \\ "
            rf"{if_false} & \text{{otherwise}} \end{{cases}}"
        )


def hyperbolic_tangent(argument: sympy.Expr) -> sympy.Expr:
    """``tanh(argument)``, folded to a float when the argument is a number.

    ``tanh(1)`` (from a protected division by zero, say) would otherwise stay symbolic and
    later appear as ``1/tanh(1)``, which the front format has no way to write.

    A symbolic argument gets the one rule of sympy's ``tanh`` that applies to this grammar's
    real expressions, ``tanh(-x) = -tanh(x)``, and no other evaluation: the others are for
    imaginary and inverse-hyperbolic arguments, which the grammar cannot write, and for an
    argument sympy can prove zero, a proof (``is_zero``) that took 5 of the 6 ms a ``tanh``
    cost on a grown tree's argument; such an argument is zero numerically anyway.
    Auto-cancellation builds about 50 of them a generation; this made it 35 % faster.
    """
    if argument.is_number:
        value = sympy.tanh(argument)
        return value.evalf() if not value.is_Number else value
    if argument.could_extract_minus_sign():
        return -sympy.tanh(-argument, evaluate=False)
    return sympy.tanh(argument, evaluate=False)


def absolute(argument: sympy.Expr) -> sympy.Expr:
    """``|argument|`` in one canonical form, the same however the expression was built.

    ``sympy.Abs`` rewrites its argument with ``signsimp(..., evaluate=False)`` and can return
    pieces of that unevaluated rewrite (``Abs(c*Abs(x))`` becomes ``c*Abs(Abs(x))``,
    denominators become ``-(x - 9.5)``), which print and parse back as a different
    expression. Here factors of known sign move outside, the sign of the rest is made
    canonical, and the ``Abs`` that remains is left unevaluated around an evaluated argument.
    """
    if argument.is_number:
        return sympy.Abs(argument)
    if argument.is_extended_nonnegative:
        return argument
    if argument.is_extended_nonpositive:
        return -argument
    if isinstance(argument, sympy.Mul):
        signed = [factor for factor in argument.args
                  if factor.is_extended_nonnegative or factor.is_extended_nonpositive]
        if signed:
            rest = [factor for factor in argument.args
                    if not (factor.is_extended_nonnegative or factor.is_extended_nonpositive)]
            outside = sympy.Mul(*(absolute(factor) for factor in signed))
            return outside * absolute(sympy.Mul(*rest))
    if argument.could_extract_minus_sign():
        argument = -argument
    return sympy.Abs(argument, evaluate=False)
