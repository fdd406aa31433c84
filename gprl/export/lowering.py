"""A policy as a straight-line program: the common form every code exporter prints.

:mod:`gprl.policy.compile` evaluates a policy's sympy expressions by walking them into
closures; an exporter must compute exactly the same thing in another language. So the
walk is done once more, here, in the same order and with the same rules, but into a list
of single-operation steps (each reads inputs, constants or earlier steps) that the C,
Structured Text and Python printers turn into one statement each:

* ``a + b + c`` is summed left to right and ``a * b * c`` multiplied left to right, as the
  closures do, so an exported function rounds as the policy does;
* a number-valued subexpression without ``pdiv``/``ite`` is one constant (``float(expr)``),
  as in the closures (``sqrt(2)`` is a literal, not a call);
* ``pdiv(a, b)`` is ``a / b`` where ``|b| > epsilon``, else 1; ``if(c, a, b)`` selects;
* a sympy ``Piecewise`` (from a user primitive's sympy form) is nested selections with NaN
  where no piece applies, as in the closures.

Identical subexpressions become one step (the program is a DAG), which only saves work:
each is still computed by the same operations. The policy's wrapper (normalisation of the
raw observation, a non-finite action applied as 0, clipping to the bounds) is part of the
program, so an exported function is a drop-in for :meth:`gprl.Policy.__call__`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import sympy

from gprl.expressions.functions import ProtectedDivision, is_boolean, ite

if TYPE_CHECKING:
    from gprl.policy.policy import Policy

__all__ = ["Operand", "Program", "Step", "UNARY_FUNCTIONS", "lower_policy"]

#: sympy functions an exported policy may call, by the name the printers know them by.
UNARY_FUNCTIONS = {
    sympy.tanh: "tanh", sympy.Abs: "abs", sympy.sin: "sin", sympy.cos: "cos", sympy.exp: "exp",
    sympy.log: "log", sympy.sqrt: "sqrt", sympy.sign: "sign", sympy.atan: "atan",
}
_RELATIONS = {
    sympy.StrictGreaterThan: ">", sympy.StrictLessThan: "<", sympy.GreaterThan: ">=",
    sympy.LessThan: "<=", sympy.Equality: "==", sympy.Unequality: "!=",
}


@dataclass(frozen=True)
class Operand:
    """What a step reads: an input (normalised observation ``index``), a constant or a step."""

    kind: str  # "input", "number", "integer" (an exponent), "boolean" or "step"
    value: float | int | bool

    @property
    def is_boolean(self) -> bool:
        return self.kind == "boolean"


@dataclass(frozen=True)
class Step:
    """One operation; its result is temporary number ``index`` of the program.

    ``operation`` is one of ``add mul pow pdiv select compare and or not`` or a name of
    :data:`UNARY_FUNCTIONS`; ``detail`` holds the comparison operator (``>`` ...) or, for
    ``pdiv``, the epsilon. ``boolean`` says whether the result is a truth value.
    """

    index: int
    operation: str
    operands: tuple[Operand, ...]
    boolean: bool = False
    detail: str | float | None = None


@dataclass(frozen=True)
class Program:
    """A policy as steps, with its wrapper.

    Attributes:
        input_names: the raw observation's entries, in order (the policy's variable names).
        input_mean, input_std: each input is used as ``(x - mean) / std``.
        steps: the operations, each after those it reads.
        outputs: per action, the operand holding its raw value.
        action_names, action_low, action_high: per action, its name and clip bounds.
        expressions: per action, the expression text (for comments).
    """

    input_names: tuple[str, ...]
    input_mean: tuple[float, ...]
    input_std: tuple[float, ...]
    steps: tuple[Step, ...]
    outputs: tuple[Operand, ...]
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    expressions: tuple[str, ...]

    @property
    def normalized(self) -> bool:
        """Whether any input is shifted or scaled (else the raw observation is used as is)."""
        return any(m != 0.0 for m in self.input_mean) or any(s != 1.0 for s in self.input_std)

    def inputs_used(self) -> tuple[int, ...]:
        """Indices of the inputs some step or output reads, in order."""
        used = {operand.value for step in self.steps for operand in step.operands if operand.kind == "input"}
        used |= {operand.value for operand in self.outputs if operand.kind == "input"}
        return tuple(sorted(int(index) for index in used))


def lower_policy(policy: Policy) -> Program:
    """The straight-line program of ``policy`` (see the module docstring).

    Raises:
        ValueError: an expression uses an operation no exporter can print (the message
            names it), or holds a constant that is not finite.
    """
    builder = _Builder({name: index for index, name in enumerate(policy.variable_names)})
    outputs = tuple(builder.lower(expr) for expr in policy.expressions)
    for expr, output in zip(policy.expressions, outputs):
        if output.is_boolean:
            raise ValueError(f"the expression {expr} is a truth value, not an action.")
    mean, std = policy.input_mean_std
    return Program(
        input_names=tuple(policy.variable_names),
        input_mean=tuple(float(value) for value in mean),
        input_std=tuple(float(value) for value in std),
        steps=tuple(builder.steps),
        outputs=outputs,
        action_names=tuple(policy.action_names),
        action_low=tuple(policy.action_low),
        action_high=tuple(policy.action_high),
        expressions=tuple(_expression_text(expr) for expr in policy.expressions),
    )


class _Builder:
    """Walks sympy expressions into steps, one per distinct subexpression."""

    def __init__(self, columns: dict[str, int]) -> None:
        self.columns = columns
        self.steps: list[Step] = []
        self._memo: dict[sympy.Basic, Operand] = {}

    def lower(self, expr: sympy.Basic) -> Operand:
        known = self._memo.get(expr)
        if known is None:
            known = self._memo[expr] = self._lower(expr)
        return known

    def _emit(self, operation: str, operands: tuple[Operand, ...], *, boolean: bool = False,
              detail: str | float | None = None) -> Operand:
        step = Step(len(self.steps), operation, operands, boolean, detail)
        self.steps.append(step)
        return Operand("step", step.index)

    def _chain(self, operation: str, arguments: tuple[sympy.Basic, ...], *, boolean: bool = False) -> Operand:
        """``a op b op c ...`` left to right, as the closures fold their arguments."""
        result = self.lower(arguments[0])
        for argument in arguments[1:]:
            result = self._emit(operation, (result, self.lower(argument)), boolean=boolean)
        return result

    def _lower(self, expr: sympy.Basic) -> Operand:
        if isinstance(expr, sympy.Symbol):
            if expr.name not in self.columns:
                raise ValueError(f"the expression uses {expr.name!r}, which is not an input of the policy.")
            return Operand("input", self.columns[expr.name])
        if expr is sympy.true or expr is sympy.false:
            return Operand("boolean", expr is sympy.true)
        if isinstance(expr, sympy.Number) or (getattr(expr, "is_number", False) and not is_boolean(expr)
                                              and not expr.has(ProtectedDivision, ite)):
            value = float(expr)
            if not math.isfinite(value):
                raise ValueError(f"the constant {expr} is not finite; an exported policy needs finite constants.")
            return Operand("number", value)
        if isinstance(expr, sympy.Piecewise):
            result = Operand("number", math.nan)
            for value, condition in reversed(expr.args):
                result = self._emit("select", (self.lower(condition), self.lower(value), result))
            return result
        if isinstance(expr, sympy.Add):
            return self._chain("add", expr.args)
        if isinstance(expr, sympy.Mul):
            return self._chain("mul", expr.args)
        if isinstance(expr, sympy.Pow):
            base, exponent = expr.args
            # An integer exponent stays an integer, as in the closures (numpy's power rounds alike).
            power = Operand("integer", int(exponent)) if isinstance(exponent, sympy.Integer) else self.lower(exponent)
            return self._emit("pow", (self.lower(base), power))
        if isinstance(expr, ProtectedDivision):
            numerator, denominator = expr.args
            return self._emit("pdiv", (self.lower(numerator), self.lower(denominator)), detail=float(expr.epsilon))
        if isinstance(expr, ite):
            return self._emit("select", tuple(self.lower(argument) for argument in expr.args))
        if type(expr) in _RELATIONS:
            left, right = expr.args
            return self._emit("compare", (self.lower(left), self.lower(right)), boolean=True,
                              detail=_RELATIONS[type(expr)])
        if isinstance(expr, (sympy.And, sympy.Or)):
            operation = "and" if isinstance(expr, sympy.And) else "or"
            return self._chain(operation, expr.args, boolean=True)
        if isinstance(expr, sympy.Not):
            return self._emit("not", (self.lower(expr.args[0]),), boolean=True)
        name = UNARY_FUNCTIONS.get(expr.func)
        if name is not None and len(expr.args) == 1:
            return self._emit(name, (self.lower(expr.args[0]),))
        raise ValueError(
            f"cannot export {type(expr).__name__} ({expr}): an exported policy may use + - * powers, "
            f"pdiv, if, comparisons, and/or/not and {', '.join(UNARY_FUNCTIONS.values())}."
        )


def _expression_text(expr: sympy.Expr) -> str:
    from gprl.expressions import format_expression

    try:
        return format_expression(expr)
    except ValueError:  # a user primitive outside the grammar: sympy's own notation
        return str(expr)
