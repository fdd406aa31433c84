"""The built-in primitives of the paper: + - * protected / tanh abs if > < and or.

Each built-in node name has its numpy, torch and sympy forms here. They are module-level
functions so they pickle; the plain arithmetic and logic forms are the ``operator``
functions, which work on all three. Torch and the sympy functions are imported inside the
function bodies, so ``gprl.gp`` imports without torch.
"""

from __future__ import annotations

import functools
import operator

import numpy as np

from gprl.gp.primitive import Primitive

__all__ = ["BUILTIN_PRIMITIVE_NAMES", "builtin_primitives"]

BUILTIN_PRIMITIVE_NAMES = (
    "add", "sub", "mul", "div", "tanh", "abs", "if_then_else", "gt", "lt", "and_", "or_",
)


def _numpy_protected_div(a: np.ndarray, b: np.ndarray, epsilon: float) -> np.ndarray:
    safe = np.abs(b) > epsilon
    return np.where(safe, a / np.where(safe, b, 1.0), 1.0)


def _numpy_if_then_else(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.where(c, a, b)


def _torch_protected_div(a, b, epsilon: float):
    import torch

    safe = torch.abs(b) > epsilon
    return torch.where(safe, a / torch.where(safe, b, torch.ones_like(b)), torch.ones_like(a))


def _torch_tanh(a):
    import torch

    return torch.tanh(a)


def _torch_abs(a):
    import torch

    return torch.abs(a)


def _torch_if_then_else(c, a, b):
    import torch

    return torch.where(c, a, b)


# The sympy forms of div and if are the expression language's functions (pdiv, ite), so a
# Primitive's sympy form and the sympy bridge's translation of the same node are identical.
def _sympy_protected_div(a, b, epsilon: float):
    from gprl.expressions.functions import protected_division

    return protected_division(epsilon)(a, b)


def _sympy_tanh(a):
    from gprl.expressions.functions import hyperbolic_tangent

    return hyperbolic_tangent(a)


def _sympy_abs(a):
    from gprl.expressions.functions import absolute

    return absolute(a)


def _sympy_if_then_else(c, a, b):
    from gprl.expressions.functions import ite

    return ite(c, a, b)


def _sympy_gt(a, b):
    import sympy

    return sympy.StrictGreaterThan(a, b)


def _sympy_lt(a, b):
    import sympy

    return sympy.StrictLessThan(a, b)


def _sympy_and(a, b):
    import sympy

    return sympy.And(a, b)


def _sympy_or(a, b):
    import sympy

    return sympy.Or(a, b)


def builtin_primitives(division_epsilon: float = 1e-6) -> dict[str, Primitive]:
    """Return the paper's function set by node name; ``div`` is protected with ``epsilon``."""
    ff, f, fff = (float, float), (float,), (bool, float, float)
    return {
        "add": Primitive("add", ff, float, np.add, operator.add, operator.add, 1, "+", True),
        "sub": Primitive("sub", ff, float, np.subtract, operator.sub, operator.sub, 1, "-", True),
        "mul": Primitive("mul", ff, float, np.multiply, operator.mul, operator.mul, 1, "*", True),
        "div": Primitive(
            "div", ff, float,
            functools.partial(_numpy_protected_div, epsilon=division_epsilon),
            functools.partial(_torch_protected_div, epsilon=division_epsilon),
            functools.partial(_sympy_protected_div, epsilon=division_epsilon),
            2, "/", True,
        ),
        "tanh": Primitive("tanh", f, float, np.tanh, _torch_tanh, _sympy_tanh, 4, "tanh"),
        "abs": Primitive("abs", f, float, np.abs, _torch_abs, _sympy_abs, 4, "abs"),
        "if_then_else": Primitive("if_then_else", fff, float, _numpy_if_then_else,
                                  _torch_if_then_else, _sympy_if_then_else, 5, "if"),
        "gt": Primitive("gt", ff, bool, np.greater, operator.gt, _sympy_gt, 4, ">", True),
        "lt": Primitive("lt", ff, bool, np.less, operator.lt, _sympy_lt, 4, "<", True),
        "and_": Primitive("and_", (bool, bool), bool, np.logical_and, operator.and_, _sympy_and,
                          4, "and", True),
        "or_": Primitive("or_", (bool, bool), bool, np.logical_or, operator.or_, _sympy_or,
                         4, "or", True),
    }
