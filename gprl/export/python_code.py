"""A policy as a standalone Python function that needs numpy only.

The function computes what :meth:`gprl.Policy.__call__` computes, operation for operation
and in the same order (:mod:`gprl.export.lowering`), so its actions are bit-identical:
one observation ``(n_inputs,)`` gives ``(n_actions,)``, a batch ``(n, n_inputs)`` gives
``(n, n_actions)``; the raw observation is normalised inside, a non-finite action is
applied as 0 and every action is clipped to its bounds.
"""

from __future__ import annotations

import keyword

from gprl.export.lowering import Operand, Program, Step
from gprl.export.naming import c_like_identifier, choose_names
from gprl.export.printer import StatementPrinter

__all__ = ["python_source"]

_FUNCTIONS = {"tanh": "np.tanh", "abs": "np.abs", "sin": "np.sin", "cos": "np.cos", "exp": "np.exp",
              "log": "np.log", "sqrt": "np.sqrt", "sign": "np.sign", "atan": "np.arctan"}
_COMPARISONS = {">": ">", "<": "<", ">=": ">=", "<=": "<=", "==": "==", "!=": "!="}


def python_source(program: Program, name: str = "policy", *, header: str = "") -> str:
    """The source of a module defining ``name(observations)`` (see the module docstring)."""
    if not c_like_identifier(name) or keyword.iskeyword(name):
        raise ValueError(f"the function name {name!r} is not a Python identifier.")
    printer = _Printer(program)
    n_inputs, n_actions = len(program.input_names), len(program.action_names)
    lines = [
        f'"""{header or "A policy exported by gprl."}',
        "",
        "Inputs (raw observation, in this order): " + ", ".join(program.input_names) + ".",
        *(f"{action} = {text}" for action, text in zip(program.action_names, program.expressions)),
        '"""',
        "",
        "import numpy as np",
        "",
        f"ACTION_LOW = np.array({list(program.action_low)!r})",
        f"ACTION_HIGH = np.array({list(program.action_high)!r})",
        "",
        "",
        f"def {name}(observations):",
        f'    """Actions ({", ".join(program.action_names)}) for observations of shape ({n_inputs},) or (n, {n_inputs})."""',
        "    x = np.asarray(observations, dtype=np.float64)",
        "    single = x.ndim == 1",
        "    if single:",
        "        x = x[None, :]",
        f"    if x.ndim != 2 or x.shape[1] != {n_inputs}:",
        f'        raise ValueError(f"observations must have shape ({n_inputs},) or (n, {n_inputs}), got {{np.shape(observations)}}")',
        "    n = x.shape[0]",
        '    with np.errstate(all="ignore"):',
        *("        " + line for line in printer.input_lines()),
        *("        " + line for step in program.steps for line in printer.step_lines(step)),
        *(f"        {local} = np.broadcast_to(np.asarray({printer.operand(output)}, dtype=np.float64), (n,))"
          for local, output in zip(printer.action_locals, program.outputs)),
        f"    actions = np.stack([{', '.join(printer.action_locals)}], axis=1)",
        "    actions = np.clip(np.where(np.isfinite(actions), actions, 0.0), ACTION_LOW, ACTION_HIGH)",
        "    return actions[0] if single else actions",
        "",
    ]
    assert n_actions == len(printer.action_locals)
    return "\n".join(lines)


class _Printer(StatementPrinter):
    integer_exponents = True

    def __init__(self, program: Program) -> None:
        reserved = {"np", "x", "n", "single", "actions", "observations", "ACTION_LOW", "ACTION_HIGH",
                    *keyword.kwlist, *(f"t{step.index}" for step in program.steps),
                    *(f"s{step.index}" for step in program.steps)}
        valid = lambda text: c_like_identifier(text) and not keyword.iskeyword(text)  # noqa: E731
        inputs = choose_names(program.input_names, lambda i: f"input_{i}", valid=valid, reserved=reserved)
        super().__init__(program, inputs)
        self.action_locals = choose_names(program.action_names, lambda i: f"action_{i}", valid=valid,
                                          reserved=reserved | set(inputs))

    def literal(self, value: float) -> str:
        return repr(float(value))

    def input_lines(self) -> list[str]:
        return [f"{self.input_locals[index]} = {value}" + ("  # normalised" if scaled else "")
                for index, value, scaled in self.scaled_inputs(lambda index: f"x[:, {index}]")]

    def step_lines(self, step: Step) -> list[str]:
        target = f"t{step.index}"
        a = [self.operand(operand) for operand in step.operands]
        operation = step.operation
        if operation in ("add", "mul"):
            return [f"{target} = {a[0]} {'+' if operation == 'add' else '*'} {a[1]}"]
        if operation == "pow":
            return [f"{target} = {a[0]} ** {a[1]}"]
        if operation == "pdiv":
            safe = f"s{step.index}"
            return [f"{safe} = np.abs({a[1]}) > {step.detail!r}",
                    f"{target} = np.where({safe}, {a[0]} / np.where({safe}, {a[1]}, 1.0), 1.0)"]
        if operation == "select":
            return [f"{target} = np.where({a[0]}, {a[1]}, {a[2]})"]
        if operation == "compare":
            return [f"{target} = {a[0]} {_COMPARISONS[str(step.detail)]} {a[1]}"]
        if operation in ("and", "or"):
            return [f"{target} = np.logical_{operation}({a[0]}, {a[1]})"]
        if operation == "not":
            return [f"{target} = np.logical_not({a[0]})"]
        return [f"{target} = {_FUNCTIONS[operation]}({a[0]})"]
