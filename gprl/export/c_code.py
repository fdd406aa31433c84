"""A policy as a C99 function: ``void name(const double observation[N], double action[M])``.

It computes what :meth:`gprl.Policy.__call__` computes for one observation, operation for
operation and in the same order (:mod:`gprl.export.lowering`), in double precision with
``<math.h>`` only: normalisation of the raw observation, protected division (``|b| >
epsilon ? a / b : 1``), a non-finite action applied as 0, clipping to the bounds. Compile
it as ISO C (``-std=c99``, no ``-ffast-math``) so that the compiler neither contracts
``a * b + c`` into a fused multiply-add nor assumes away NaN: then it agrees with the
policy to the last bit except where the C library's ``tanh``, ``exp``, ... round
differently from numpy's (a few units in the last place).
"""

from __future__ import annotations

import math

from gprl.export.lowering import Operand, Program, Step
from gprl.export.naming import c_like_identifier, choose_names
from gprl.export.printer import StatementPrinter

__all__ = ["C_KEYWORDS", "c_source"]

C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary observation action""".split())
_FUNCTIONS = {"tanh": "tanh", "abs": "fabs", "sin": "sin", "cos": "cos", "exp": "exp", "log": "log",
              "sqrt": "sqrt", "atan": "atan"}
_COMPARISONS = {">": ">", "<": "<", ">=": ">=", "<=": "<=", "==": "==", "!=": "!="}


def c_source(program: Program, name: str = "gprl_policy", *, header: str = "") -> str:
    """A self-contained C99 translation unit defining ``name`` (see the module docstring)."""
    if not c_like_identifier(name) or name in C_KEYWORDS:
        raise ValueError(f"the function name {name!r} is not a C identifier.")
    printer = _Printer(program)
    n_inputs, n_actions = len(program.input_names), len(program.action_names)
    comment = [header or "A policy exported by gprl.", "",
               *(f"observation[{i}] = {input_name}" for i, input_name in enumerate(program.input_names)),
               *(f"action[{i}] = {action}: {text}" for i, (action, text)
                 in enumerate(zip(program.action_names, program.expressions)))]
    lines = ["/*", *(f" * {line}".rstrip() for line in comment), " */", "#include <math.h>", "",
             f"void {name}(const double observation[{n_inputs}], double action[{n_actions}])", "{"]
    lines += ["    " + line for line in printer.input_lines()]
    lines += ["    " + line for step in program.steps for line in printer.step_lines(step)]
    for index, output in enumerate(program.outputs):
        local = printer.action_locals[index]
        low, high = _literal(program.action_low[index]), _literal(program.action_high[index])
        lines += [f"    double {local} = {printer.operand(output)};",
                  f"    if (!isfinite({local})) {local} = 0.0;",
                  f"    action[{index}] = {local} < {low} ? {low} : ({local} > {high} ? {high} : {local});"]
    lines += ["}", ""]
    return "\n".join(lines)


def _literal(value: float) -> str:
    """A double literal that reads back as exactly ``value`` (repr is the shortest such)."""
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    text = repr(float(value))
    return f"({text})" if text.startswith("-") else text


class _Printer(StatementPrinter):
    booleans = ("0", "1")

    def __init__(self, program: Program) -> None:
        reserved = set(C_KEYWORDS) | {f"t{step.index}" for step in program.steps}
        valid = lambda text: c_like_identifier(text) and not text.startswith("_")  # noqa: E731
        inputs = choose_names(program.input_names, lambda i: f"input_{i}", valid=valid, reserved=reserved)
        super().__init__(program, inputs)
        self.action_locals = choose_names([f"{n}_value" for n in program.action_names], lambda i: f"action_{i}_value",
                                          valid=valid, reserved=reserved | set(inputs))

    def literal(self, value: float) -> str:
        return _literal(value)

    def input_lines(self) -> list[str]:
        return [f"const double {self.input_locals[index]} = {value};"
                + (" /* normalised, as the equations read it */" if scaled else "")
                for index, value, scaled in self.scaled_inputs(lambda index: f"observation[{index}]")]

    def step_lines(self, step: Step) -> list[str]:
        a = [self.operand(operand) for operand in step.operands]
        declaration = f"const {'int' if step.boolean else 'double'} t{step.index} = "
        operation = step.operation
        if operation in ("add", "mul"):
            value = f"{a[0]} {'+' if operation == 'add' else '*'} {a[1]}"
        elif operation == "pow":
            value = f"{a[0]} * {a[0]}" if step.operands[1] == Operand("integer", 2) else f"pow({a[0]}, {a[1]})"
        elif operation == "pdiv":
            value = f"fabs({a[1]}) > {_literal(float(step.detail))} ? {a[0]} / {a[1]} : 1.0"
        elif operation == "select":
            value = f"{a[0]} ? {a[1]} : {a[2]}"
        elif operation == "compare":
            value = f"{a[0]} {_COMPARISONS[str(step.detail)]} {a[1]}"
        elif operation in ("and", "or"):
            value = f"{a[0]} {'&&' if operation == 'and' else '||'} {a[1]}"
        elif operation == "not":
            value = f"!{a[0]}"
        elif operation == "sign":  # NaN stays NaN, as numpy's sign
            value = f"{a[0]} > 0.0 ? 1.0 : ({a[0]} < 0.0 ? -1.0 : {a[0]})"
        else:
            value = f"{_FUNCTIONS[operation]}({a[0]})"
        return [declaration + value + ";"]
