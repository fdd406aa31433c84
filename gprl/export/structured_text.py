"""A policy as an IEC 61131-3 Structured Text function block, for PLCs.

``FUNCTION_BLOCK name`` has one ``LREAL`` input per observation entry (the raw observation;
it is normalised inside) and one ``LREAL`` output per action. The body computes what
:meth:`gprl.Policy.__call__` computes, one assignment per operation and in the same order
(:mod:`gprl.export.lowering`), using only the standard's operators and functions
(``ABS SQRT LN EXP SIN COS ATAN EXPT LIMIT``):

* protected division is ``IF ABS(b) > epsilon THEN t := a / b; ELSE t := 1.0; END_IF;``;
* ``tanh`` is not a standard function, so it is ``1 - 2 / (EXP(2 x) + 1)``: exact at both
  saturations, within about 1e-16 of tanh near 0 (absolute);
* ``sign`` is an ``IF`` that passes 0 and NaN through, as numpy's does;
* a non-finite action (``NOT (a = a)`` is NaN; ``ABS(a) > 1.7976931348623157E308`` is an
  infinity) is applied as 0, then ``LIMIT(low, a, high)`` clips it.

All variables are ``LREAL`` (IEEE double), so literals are read as ``LREAL`` and keep their
digits. Names that are ST keywords, contain ``__`` or collide (ST ignores case) are replaced
by ``input_<i>``; the header comment lists which input is which.
"""

from __future__ import annotations

import math

from gprl.export.lowering import Operand, Program, Step
from gprl.export.naming import choose_names
from gprl.export.printer import StatementPrinter

__all__ = ["ST_KEYWORDS", "structured_text_source"]

ST_KEYWORDS = frozenset(word.lower() for word in """ABS ACOS AND ANY ARRAY ASIN AT ATAN BOOL BY BYTE CASE CONSTANT COS
DATE DINT DO DT DWORD ELSE ELSIF END_CASE END_FOR END_FUNCTION END_FUNCTION_BLOCK END_IF END_PROGRAM END_REPEAT
END_STRUCT END_TYPE END_VAR END_WHILE EXIT EXP EXPT FALSE FOR FUNCTION FUNCTION_BLOCK IF INT LIMIT LINT LN LOG
LREAL LWORD MAX MIN MOD NOT OF OR PROGRAM REAL REPEAT RETAIN RETURN SIN SINT SQRT STRING STRUCT TAN THEN TIME TO
TOD TRUE TYPE UDINT UINT ULINT UNTIL USINT VAR VAR_EXTERNAL VAR_GLOBAL VAR_INPUT VAR_IN_OUT VAR_OUTPUT VAR_TEMP
WHILE WORD XOR""".split())
LREAL_MAX = "1.7976931348623157E308"
_FUNCTIONS = {"abs": "ABS", "sin": "SIN", "cos": "COS", "exp": "EXP", "log": "LN", "sqrt": "SQRT", "atan": "ATAN"}
_COMPARISONS = {">": ">", "<": "<", ">=": ">=", "<=": "<=", "==": "=", "!=": "<>"}


def structured_text_source(program: Program, name: str = "GPRL_POLICY", *, header: str = "") -> str:
    """The text of ``FUNCTION_BLOCK name`` (see the module docstring)."""
    if not _valid(name) or name.lower() in ST_KEYWORDS:
        raise ValueError(f"the function block name {name!r} is not a Structured Text identifier.")
    printer = _Printer(program, name)
    comments = [header or "A policy exported by gprl.",
                *(f"{action} = {text}" for action, text in zip(program.action_names, program.expressions))]
    lines = [f"FUNCTION_BLOCK {name}", *(f"(* {_comment(text)} *)" for text in comments), "VAR_INPUT"]
    lines += [f"    {local} : LREAL; (* {_comment(raw)}, raw *)" for local, raw in zip(printer.inputs, program.input_names)]
    lines += ["END_VAR", "VAR_OUTPUT"]
    lines += [f"    {local} : LREAL;" for local in printer.outputs]
    lines += ["END_VAR"]
    locals_ = [f"    z{index} : LREAL;" for index in program.inputs_used()]
    locals_ += [f"    t{step.index} : {'BOOL' if step.boolean else 'LREAL'};" for step in program.steps]
    locals_ += [f"    {local} : LREAL;" for local in printer.raw_outputs]
    lines += ["VAR", *locals_, "END_VAR"]
    lines += printer.input_lines()
    lines += [line for step in program.steps for line in printer.step_lines(step)]
    for index, output in enumerate(program.outputs):
        raw, local = printer.raw_outputs[index], printer.outputs[index]
        low, high = _literal(program.action_low[index]), _literal(program.action_high[index])
        lines += [f"{raw} := {printer.operand(output)};",
                  f"IF NOT ({raw} = {raw}) OR ABS({raw}) > {LREAL_MAX} THEN",
                  f"    {raw} := 0.0;",
                  "END_IF;",
                  f"{local} := LIMIT({low}, {raw}, {high});"]
    lines += ["END_FUNCTION_BLOCK", ""]
    return "\n".join(lines)


def _valid(name: str) -> bool:
    """An ST identifier: letters, digits and single underscores, not starting with a digit or ending in ``_``."""
    import re

    return re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) is not None and "__" not in name and not name.endswith("_")


def _comment(text: str) -> str:
    return text.replace("(*", "( *").replace("*)", "* )")


def _literal(value: float) -> str:
    """An LREAL literal that reads back as exactly ``value`` (``1.0E-6``, ``(-2.5)``)."""
    if not math.isfinite(value):
        raise ValueError(f"Structured Text has no literal for {value}; give the policy finite action bounds.")
    mantissa, _, exponent = repr(float(value)).partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    text = f"{mantissa}E{int(exponent)}" if exponent else mantissa
    return f"({text})" if text.startswith("-") else text


class _Printer(StatementPrinter):
    booleans = ("FALSE", "TRUE")

    def __init__(self, program: Program, block_name: str) -> None:
        super().__init__(program, [f"z{index}" for index in range(len(program.input_names))])
        reserved = set(ST_KEYWORDS) | {block_name, *(f"z{i}" for i in range(len(program.input_names))),
                                       *(f"t{step.index}" for step in program.steps)}
        self.inputs = choose_names(program.input_names, lambda i: f"input_{i}", valid=_valid, reserved=reserved,
                                   case_sensitive=False)
        reserved |= set(self.inputs)
        self.outputs = choose_names(program.action_names, lambda i: f"action_{i}", valid=_valid,
                                    reserved=reserved, case_sensitive=False)
        reserved |= set(self.outputs)
        self.raw_outputs = choose_names([f"{n}_raw" for n in self.outputs], lambda i: f"action_{i}_raw",
                                        valid=_valid, reserved=reserved, case_sensitive=False)

    def literal(self, value: float) -> str:
        return _literal(value)

    def input_lines(self) -> list[str]:
        return [f"z{index} := {value};" for index, value, _ in self.scaled_inputs(lambda index: self.inputs[index])]

    def step_lines(self, step: Step) -> list[str]:
        a = [self.operand(operand) for operand in step.operands]
        target = f"t{step.index}"
        operation = step.operation
        if operation == "pdiv":
            return [f"IF ABS({a[1]}) > {_literal(float(step.detail))} THEN", f"    {target} := {a[0]} / {a[1]};",
                    "ELSE", f"    {target} := 1.0;", "END_IF;"]
        if operation == "select":
            return [f"IF {a[0]} THEN", f"    {target} := {a[1]};", "ELSE", f"    {target} := {a[2]};", "END_IF;"]
        if operation == "sign":
            return [f"IF {a[0]} > 0.0 THEN", f"    {target} := 1.0;", f"ELSIF {a[0]} < 0.0 THEN",
                    f"    {target} := -1.0;", "ELSE", f"    {target} := {a[0]};", "END_IF;"]
        if operation in ("add", "mul"):
            value = f"{a[0]} {'+' if operation == 'add' else '*'} {a[1]}"
        elif operation == "pow":
            value = f"{a[0]} * {a[0]}" if step.operands[1] == Operand("integer", 2) else f"EXPT({a[0]}, {a[1]})"
        elif operation == "compare":
            value = f"{a[0]} {_COMPARISONS[str(step.detail)]} {a[1]}"
        elif operation in ("and", "or"):
            value = f"{a[0]} {operation.upper()} {a[1]}"
        elif operation == "not":
            value = f"NOT {a[0]}"
        elif operation == "tanh":
            value = f"1.0 - 2.0 / (EXP(2.0 * {a[0]}) + 1.0)"
        else:
            value = f"{_FUNCTIONS[operation]}({a[0]})"
        return [f"{target} := {value};"]
