"""The nodes a policy tree is built from: function nodes (Primitive) and constants (Constant).

A policy tree is a typed DEAP ``PrimitiveTree`` over two types, ``float`` and ``bool``; the
root returns ``float``. Every function node is described once by a :class:`Primitive` that
carries its numpy, torch and sympy forms, so the population interpreter, the sympy bridge and
the exporters can never disagree about what a node name means. A user's primitive is
checked when it is defined (names, types, arity, finite outputs on zeros and negatives),
not in generation 37; :func:`check_counterparts` compares its sympy and torch forms with
numpy when it joins a :class:`~gprl.gp.primitive_set.PolicyPrimitiveSet`.

Ephemeral constants are :class:`Constant` nodes (``node.name == "z"``, value in
``node.value``), drawn from the caller's generator.

Torch and sympy are imported lazily inside the function bodies, so ``gprl.gp`` imports
without either.
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from deap import gp

__all__ = [
    "CONSTANT_NAME",
    "INFIX_PRECEDENCE",
    "NAME_PATTERN",
    "Constant",
    "Primitive",
    "check_counterparts",
    "type_label",
]

#: Node name of the ephemeral constant.
CONSTANT_NAME = "z"

#: Binding strength of the front-format infix operators (higher binds tighter).
INFIX_PRECEDENCE = {"or": 1, "and": 2, ">": 3, "<": 3, "+": 4, "-": 4, "*": 5, "/": 5}

#: What a node or variable name must match: a Python identifier.
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_TYPE_NAMES = {float: "float", bool: "bool"}


class _ConstantMeta(gp.MetaEphemeral):
    """Metaclass making :class:`Constant` a DEAP ephemeral that is an ordinary class.

    DEAP 1.4 builds ephemerals with ``MetaEphemeral(name, func, ret)`` and draws their
    value from the global ``random`` module. Here the value comes from the caller's
    generator instead, and the class is defined at module level so it pickles by reference
    (DEAP's own ephemerals are rebuilt as new classes in every worker process).
    """

    def __new__(mcs, name: str, bases: tuple, namespace: dict):  # noqa: N804 - metaclass
        return type.__new__(mcs, name, bases, namespace)

    def __init__(cls, name: str, bases: tuple, namespace: dict) -> None:
        type.__init__(cls, name, bases, namespace)


class Constant(gp.Terminal, metaclass=_ConstantMeta):
    """An ephemeral float constant node (``node.name == "z"``, value in ``node.value``).

    Nodes of a ``PrimitiveTree`` are shared between copies of a tree, so a constant is never
    changed in place: mutation builds a new ``Constant``.
    """

    __slots__ = ()
    name = CONSTANT_NAME
    ret = float
    conv_fct = repr  # prefix strings show the number itself, e.g. add(theta, -1.5)

    def __init__(self, value: float) -> None:
        # A python float, because repr(np.float64(1.5)) == "np.float64(1.5)" in numpy 2.
        self.value = float(value)

    @classmethod
    def draw(cls, rng: np.random.Generator, low: float, high: float) -> Constant:
        """Draw a constant uniformly from ``[low, high]`` with the caller's generator."""
        return cls(rng.uniform(low, high))

    def __reduce__(self) -> tuple:
        # The slots name/ret/conv_fct are class attributes here; pickle must not set them.
        return (Constant, (self.value,))

    def __repr__(self) -> str:
        return f"Constant({self.value!r})"


def type_label(types_: Iterable[type]) -> str:
    """Types as they read in messages: ``float, bool``."""
    return ", ".join(_TYPE_NAMES.get(t, repr(t)) for t in types_)


def _sample_inputs(input_types: Sequence[type]) -> dict[str, list[np.ndarray]]:
    """Inputs every primitive must map to finite outputs: zeros, negatives, mixed signs."""
    floats = {
        "zeros": np.zeros(7),
        "negatives": np.array([-1e-8, -1e-3, -0.5, -1.0, -3.0, -20.0, -1e3]),
        "mixed": np.array([-20.0, -1.0, -1e-7, 0.0, 1e-7, 1.0, 20.0]),
    }
    booleans = {
        "zeros": np.zeros(7, dtype=bool),
        "negatives": np.ones(7, dtype=bool),
        "mixed": np.array([True, False, True, True, False, False, True]),
    }
    samples: dict[str, list[np.ndarray]] = {}
    for regime in floats:
        arguments = []
        for index, type_ in enumerate(input_types):
            base = floats[regime] if type_ is float else booleans[regime]
            # Rolling each argument differently mixes signs *between* arguments too.
            arguments.append(np.roll(base, 2 * index).copy())
        samples[regime] = arguments
    return samples


def _accepts_arity(function: Callable, arity: int) -> bool | None:
    """Whether ``function`` can be called with ``arity`` positional arguments (None: unknown)."""
    n_inputs = getattr(function, "nin", None)
    if isinstance(function, np.ufunc) and isinstance(n_inputs, int):
        return n_inputs == arity
    try:
        signature = inspect.signature(function)
    except (TypeError, ValueError):
        return None
    try:
        signature.bind(*range(arity))
    except TypeError:
        return False
    return True


@dataclass(frozen=True)
class Primitive:
    """A function node: its node name, types, and numpy/torch/sympy forms.

    Constructing a ``Primitive`` checks it: names and types, the arity of each form, a
    positive complexity, and that the numpy form maps zeros, negatives and mixed-sign inputs
    to finite outputs of the input shape and the declared dtype. The sympy and torch forms
    are compared with numpy when the primitive is added to a :class:`PolicyPrimitiveSet`.

    Attributes:
        name: the node name in trees (a Python identifier, e.g. ``"add"``, ``"sin"``).
        input_types: ``float``/``bool`` per argument; the arity is their number.
        output_type: ``float`` or ``bool``.
        numpy: elementwise function on numpy arrays of equal shape (bools as ``bool``).
        torch: the same on torch tensors (bools as ``torch.bool``).
        sympy: builds the sympy expression from sympy arguments.
        complexity: default complexity weight of one such node.
        symbol: how the node prints (``"+"``, ``"tanh"``); defaults to ``name``.
        infix: print as ``a symbol b`` (only for the front-format operators), else
            ``symbol(a, b)``.
    """

    name: str
    input_types: tuple[type, ...]
    output_type: type
    numpy: Callable[..., Any]
    torch: Callable[..., Any]
    sympy: Callable[..., Any] | None
    complexity: float = 1
    symbol: str | None = None
    infix: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_types", tuple(self.input_types))
        if self.symbol is None:
            object.__setattr__(self, "symbol", self.name)
        self._check_structure()
        self._check_numpy_outputs()

    @property
    def arity(self) -> int:
        """Number of arguments."""
        return len(self.input_types)

    def _fail(self, problem: str, error: type[Exception] = ValueError) -> None:
        raise error(f"primitive {self.name!r}: {problem}")

    def _check_structure(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise ValueError(
                f"primitive name must be a Python identifier (letters, digits, _), "
                f"got {self.name!r}."
            )
        if not self.input_types:
            self._fail("input_types is empty; a primitive needs at least one argument "
                       "(terminals are variables, constants and true/false).")
        for type_ in (*self.input_types, self.output_type):
            if type_ not in (float, bool):
                self._fail(
                    f"types must be float or bool, got {type_!r} in input_types="
                    f"({type_label(self.input_types)}) -> {type_label([self.output_type])}.",
                    TypeError,
                )
        for form in ("numpy", "torch", "sympy"):
            function = getattr(self, form)
            if function is None:
                self._fail(
                    f"no {form} counterpart ({form}=None); pass a callable taking "
                    f"{self.arity} argument(s), e.g. "
                    + ("sympy.sin, so the policy can be simplified and exported."
                       if form == "sympy" else f"the {form} version of the function.")
                )
            if not callable(function):
                self._fail(f"the {form} form must be callable, got {function!r}.", TypeError)
            if _accepts_arity(function, self.arity) is False:
                self._fail(
                    f"the {form} function cannot take {self.arity} argument(s) but "
                    f"input_types has {self.arity} ({type_label(self.input_types)}); make "
                    f"the function's parameters match input_types.",
                    TypeError,
                )
        complexity = self.complexity
        if (isinstance(complexity, bool) or not isinstance(complexity, (int, float))
                or not math.isfinite(complexity) or complexity <= 0):
            self._fail(f"complexity must be a positive finite number, got {complexity!r}.")
        if not isinstance(self.symbol, str) or not self.symbol:
            self._fail(f"symbol must be a non-empty string, got {self.symbol!r}.", TypeError)
        if self.infix and (self.arity != 2 or self.symbol not in INFIX_PRECEDENCE):
            self._fail(
                f"infix printing is only for the binary front-format operators "
                f"{sorted(INFIX_PRECEDENCE)}, got symbol {self.symbol!r} with arity "
                f"{self.arity}; use infix=False to print {self.symbol}(...)."
            )

    def _check_numpy_outputs(self) -> None:
        for regime, arguments in _sample_inputs(self.input_types).items():
            try:
                with np.errstate(all="ignore"):
                    output = self.numpy(*arguments)
            except Exception as error:  # a user function may raise anything
                self._fail(f"the numpy function raised {error!r} on {regime} inputs "
                           f"{[a.tolist() for a in arguments]}.")
            output = np.asarray(output)
            if output.shape != arguments[0].shape:
                self._fail(
                    f"the numpy function returned shape {output.shape} for inputs of shape "
                    f"{arguments[0].shape}; it must work elementwise (use np.where, "
                    f"np.broadcast_to or np.full_like for constants)."
                )
            if self.output_type is bool and output.dtype != np.bool_:
                self._fail(f"declared output_type bool but the numpy function returned "
                           f"dtype {output.dtype}; return a boolean array.", TypeError)
            if self.output_type is float:
                if not np.issubdtype(output.dtype, np.floating):
                    self._fail(f"declared output_type float but the numpy function returned "
                               f"dtype {output.dtype}; return a float array.", TypeError)
                if not np.all(np.isfinite(output)):
                    self._fail(
                        f"the numpy function gives non-finite output on {regime} inputs "
                        f"{[a.tolist() for a in arguments]} -> {output.tolist()}; protect it "
                        f"(e.g. log(abs(x) + 1e-6), or a guarded division) so every input "
                        f"gives a finite value."
                    )


def check_counterparts(primitive: Primitive) -> None:
    """Check that the sympy and torch forms compute what the numpy form computes."""
    import sympy

    arguments = _sample_inputs(primitive.input_types)["mixed"]
    with np.errstate(all="ignore"):
        expected = np.asarray(primitive.numpy(*arguments))
    # A bool argument is a comparison, since sympy symbols count as numbers, not booleans.
    symbols = [sympy.Symbol(f"x{index}", real=True) for index in range(primitive.arity)]
    placeholders = [sympy.StrictGreaterThan(symbol, 0) if type_ is bool else symbol
                    for symbol, type_ in zip(symbols, primitive.input_types)]
    expression = _call_sympy(primitive, placeholders)
    if not isinstance(expression, sympy.Basic):
        raise TypeError(f"primitive {primitive.name!r}: the sympy function must build a sympy "
                        f"expression, got {type(expression).__name__} {expression!r}.")
    for row in (0, 3, 5):
        values = [(sympy.true if a[row] else sympy.false) if a.dtype == np.bool_
                  else sympy.Float(float(a[row])) for a in arguments]
        result = _call_sympy(primitive, values)
        try:
            value = bool(result) if primitive.output_type is bool else float(result)
        except (TypeError, ValueError) as error:
            raise ValueError(f"primitive {primitive.name!r}: the sympy form gives {result} at "
                             f"{values}, which is not a number: {error}.") from error
        if not np.isclose(value, expected[row], rtol=1e-6, atol=1e-9):
            raise ValueError(
                f"primitive {primitive.name!r}: sympy form {expression} gives {value} at "
                f"{[a[row].item() for a in arguments]} but numpy gives {expected[row]}; make "
                f"both forms compute the same function."
            )
    _check_torch_counterpart(primitive, arguments, expected)


def _call_sympy(primitive: Primitive, arguments: list) -> Any:
    try:
        return primitive.sympy(*arguments)
    except Exception as error:  # a user function may raise anything
        raise ValueError(f"primitive {primitive.name!r}: the sympy function raised {error!r} "
                         f"on {arguments}.") from error


def _check_torch_counterpart(primitive: Primitive, arguments: list[np.ndarray],
                             expected: np.ndarray) -> None:
    try:
        import torch
    except ImportError:  # gp/ works without torch; the fitness module will need it
        return
    tensors = [torch.from_numpy(a.copy()) for a in arguments]
    try:
        output = primitive.torch(*tensors)
    except Exception as error:
        raise ValueError(f"primitive {primitive.name!r}: the torch function raised {error!r} "
                         f"on tensors {[t.tolist() for t in tensors]}.") from error
    if not isinstance(output, torch.Tensor) or tuple(output.shape) != expected.shape:
        raise ValueError(f"primitive {primitive.name!r}: the torch function must return a "
                         f"tensor of shape {expected.shape}, got {output!r}.")
    if (output.dtype == torch.bool) != (primitive.output_type is bool):
        raise TypeError(f"primitive {primitive.name!r}: declared output_type "
                        f"{type_label([primitive.output_type])} but the torch function "
                        f"returned dtype {output.dtype}.")
    if not np.allclose(output.detach().numpy(), expected, rtol=1e-6, atol=1e-9):
        raise ValueError(f"primitive {primitive.name!r}: torch form gives "
                         f"{output.tolist()} but numpy gives {expected.tolist()} on "
                         f"{[a.tolist() for a in arguments]}; make both compute the same.")

