"""Run a Structured Text function block parsed by the independent grammar ``st_subset.lark``.

The semantics are the standard's, on IEEE doubles (numpy float64, so that division by zero
and overflow give inf/NaN as on a PLC's FPU rather than Python exceptions): LREAL
arithmetic, BOOL logic, ABS SQRT LN EXP SIN COS ATAN EXPT LIMIT. Assigning to an
undeclared variable, reading one never assigned, or a type mismatch is an error, so a
malformed block cannot pass by accident.
"""

from __future__ import annotations

from pathlib import Path

import lark
import numpy as np

GRAMMAR = lark.Lark((Path(__file__).parent / "st_subset.lark").read_text(), parser="lalr")
_FUNCTIONS = {"ABS": np.abs, "SQRT": np.sqrt, "LN": np.log, "EXP": np.exp, "SIN": np.sin, "COS": np.cos,
              "ATAN": np.arctan}
_OPERATORS = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}
_COMPARE = {"=": np.equal, "<>": np.not_equal, "<": np.less, ">": np.greater, "<=": np.less_equal,
            ">=": np.greater_equal}


class FunctionBlock:
    """A parsed block: ``block(**inputs)`` returns ``{output name: value}``."""

    def __init__(self, text: str) -> None:
        tree = GRAMMAR.parse(text)
        self.name = str(tree.children[0])
        self.types: dict[str, str] = {}
        self.inputs: list[str] = []
        self.outputs: list[str] = []
        self.statements = []
        for child in tree.children[1:]:
            if isinstance(child, lark.Tree) and child.data == "section":
                kind = str(child.children[0]).upper()
                for declaration in child.children[1:]:
                    name, type_ = str(declaration.children[0]).lower(), str(declaration.children[1]).upper()
                    assert name not in self.types, f"{name} declared twice"
                    self.types[name] = type_
                    {"VAR_INPUT": self.inputs, "VAR_OUTPUT": self.outputs}.get(kind, []).append(name)
            else:
                self.statements.append(child)

    def __call__(self, **inputs: float) -> dict[str, float]:
        values = {name.lower(): np.float64(value) for name, value in inputs.items()}
        assert set(values) == set(self.inputs), f"inputs {sorted(values)} != declared {self.inputs}"
        with np.errstate(all="ignore"):
            for statement in self.statements:
                self._run(statement, values)
        return {name: float(values[name]) for name in self.outputs}

    def _run(self, statement: lark.Tree, values: dict) -> None:
        if statement.data == "assignment":
            name = str(statement.children[0]).lower()
            assert name in self.types and name not in self.inputs, f"cannot assign {name}"
            value = self._value(statement.children[1], values)
            assert isinstance(value, np.bool_) == (self.types[name] == "BOOL"), f"type mismatch assigning {name}"
            values[name] = value
            return
        branches = [(statement.children[0], [c for c in statement.children[1:]
                                             if not (isinstance(c, lark.Tree) and c.data in ("elsif", "else_part"))])]
        otherwise = []
        for child in statement.children[1:]:
            if isinstance(child, lark.Tree) and child.data == "elsif":
                branches.append((child.children[0], child.children[1:]))
            elif isinstance(child, lark.Tree) and child.data == "else_part":
                otherwise = child.children
        for condition, body in branches:
            test = self._value(condition, values)
            assert isinstance(test, np.bool_), "IF needs a BOOL condition"
            if test:
                for inner in body:
                    self._run(inner, values)
                return
        for inner in otherwise:
            self._run(inner, values)

    def _value(self, node, values: dict):
        kind = node.data
        if kind == "number":
            return np.float64(float(node.children[0]))
        if kind in ("true", "false"):
            return np.bool_(kind == "true")
        if kind == "variable":
            name = str(node.children[0]).lower()
            assert name in values, f"{name} read before it is assigned"
            return values[name]
        if kind == "negate":
            return -self._real(node.children[0], values)
        if kind == "not_":
            return np.logical_not(self._boolean(node.children[0], values))
        if kind in ("and_", "or_"):
            left, right = (self._boolean(child, values) for child in node.children)
            return np.logical_and(left, right) if kind == "and_" else np.logical_or(left, right)
        if kind == "arithmetic":
            left, operator, right = node.children
            return _OPERATORS[str(operator)](self._real(left, values), self._real(right, values))
        if kind == "compare":
            left, operator, right = node.children
            return np.bool_(_COMPARE[str(operator)](self._value(left, values), self._value(right, values)))
        if kind == "call":
            name, *arguments = node.children
            name = str(name).upper()
            reals = [self._real(argument, values) for argument in arguments]
            if name == "EXPT":
                return np.power(*reals)
            if name == "LIMIT":
                low, value, high = reals
                return np.minimum(np.maximum(value, low), high)
            (argument,) = reals
            return _FUNCTIONS[name](argument)
        raise AssertionError(f"unexpected node {kind}")

    def _real(self, node, values: dict) -> np.float64:
        value = self._value(node, values)
        assert isinstance(value, np.float64), f"expected an LREAL, got {value!r}"
        return value

    def _boolean(self, node, values: dict) -> np.bool_:
        value = self._value(node, values)
        assert isinstance(value, np.bool_), f"expected a BOOL, got {value!r}"
        return value
