"""What the three code printers share: how an operand reads, and how an input is normalised."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

from gprl.export.lowering import Operand, Program

__all__ = ["StatementPrinter"]


class StatementPrinter:
    """Base of the printers: step ``k`` is the local ``t<k>``; the rest is the language's.

    Subclasses set :attr:`booleans` (false, true) and :meth:`literal`, and whether an
    integer exponent prints as an integer (Python) or as a real literal (C, ST).
    """

    booleans = ("False", "True")
    integer_exponents = False

    def __init__(self, program: Program, input_locals: Sequence[str]) -> None:
        self.program = program
        self.input_locals = list(input_locals)

    def literal(self, value: float) -> str:
        raise NotImplementedError

    def operand(self, operand: Operand) -> str:
        if operand.kind == "input":
            return self.input_locals[int(operand.value)]
        if operand.kind == "step":
            return f"t{operand.value}"
        if operand.kind == "boolean":
            return self.booleans[bool(operand.value)]
        if operand.kind == "integer" and self.integer_exponents:
            return str(int(operand.value))
        return self.literal(float(operand.value))

    def scaled_inputs(self, raw: Callable[[int], str]) -> Iterator[tuple[int, str, bool]]:
        """Per input the equations read: its index, the text of its value the equations
        see (``raw(index)`` normalised), and whether that differs from the raw value."""
        program = self.program
        for index in program.inputs_used():
            mean, std = program.input_mean[index], program.input_std[index]
            if (mean, std) == (0.0, 1.0):
                yield index, raw(index), False
            else:
                yield index, f"({raw(index)} - {self.literal(mean)}) / {self.literal(std)}", True
