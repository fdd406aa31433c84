"""Compiling sympy expressions into numpy and torch functions of an input matrix.

The numpy and torch forms of a policy are compiled by walking the expression once into
nested closures (no code generation, no ``eval``), so both follow exactly the same rules,
including protected division (``pdiv``) and ``ite``; a :class:`Backend` supplies the array
library's elementwise operations. :func:`torch_policy_module` wraps the compiled torch
functions with a policy's normalisation, non-finite handling and clipping.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy

from gprl.expressions.functions import ProtectedDivision, is_boolean, ite

if TYPE_CHECKING:
    import torch

    from gprl.policy.policy import Policy

__all__ = [
    "Backend",
    "CompiledExpression",
    "compile_expression",
    "numpy_backend",
    "torch_backend",
    "torch_policy_module",
]


class Backend:
    """Elementwise operations of one array library, for :func:`compile_expression`."""

    def __init__(self, module: Any, functions: Mapping[Any, Callable[..., Any]]) -> None:
        self.module = module
        self.functions = functions


def numpy_backend() -> Backend:
    """The numpy operations, for the numpy form of a policy."""
    return Backend(np, {
        sympy.tanh: np.tanh, sympy.Abs: np.abs, sympy.sin: np.sin, sympy.cos: np.cos,
        sympy.exp: np.exp, sympy.log: np.log, sympy.sqrt: np.sqrt, sympy.sign: np.sign,
        sympy.atan: np.arctan,
    })


def torch_backend() -> Backend:
    """The torch operations, for the torch form of a policy (imports torch)."""
    import torch

    return Backend(torch, {
        sympy.tanh: torch.tanh, sympy.Abs: torch.abs, sympy.sin: torch.sin,
        sympy.cos: torch.cos, sympy.exp: torch.exp, sympy.log: torch.log,
        sympy.sqrt: torch.sqrt, sympy.sign: torch.sign, sympy.atan: torch.atan,
    })


def _where(backend: Backend, condition: Any, if_true: Any, if_false: Any, like: Any) -> Any:
    if backend.module is np:
        return np.where(condition, if_true, if_false)
    torch = backend.module
    as_tensor = (lambda v: v if isinstance(v, torch.Tensor)
                 else torch.full_like(like, float(v)))
    condition = condition if isinstance(condition, torch.Tensor) else \
        torch.full_like(like, bool(condition), dtype=torch.bool)
    return torch.where(condition, as_tensor(if_true), as_tensor(if_false))


def _protected_divide(backend: Backend, numerator: Any, denominator: Any, epsilon: float,
                      like: Any) -> Any:
    xp = backend.module
    if backend.module is not np:
        numerator = numerator if isinstance(numerator, xp.Tensor) else xp.full_like(like, numerator)
        denominator = denominator if isinstance(denominator, xp.Tensor) else \
            xp.full_like(like, denominator)
    safe = xp.abs(denominator) > epsilon
    ones = 1.0
    return _where(backend, safe, numerator / _where(backend, safe, denominator, ones, like),
                  ones, like)


CompiledExpression = Callable[[Any], Any]


def compile_expression(expr: sympy.Basic, columns: Mapping[str, int],
                       backend: Backend) -> CompiledExpression:
    """Turn ``expr`` into a function of the input matrix (n, n_inputs) -> values (n,) or scalar."""
    if isinstance(expr, sympy.Symbol):
        index = columns[expr.name]
        return lambda inputs: inputs[:, index]
    if expr is sympy.true or expr is sympy.false:
        value = expr is sympy.true
        return lambda inputs: value
    if isinstance(expr, sympy.Number) or (getattr(expr, "is_number", False)
                                          and not is_boolean(expr)
                                          and not expr.has(ProtectedDivision, ite)):
        value = float(expr)
        return lambda inputs: value
    if isinstance(expr, sympy.Piecewise):  # e.g. from a user primitive's sympy form
        return _compile_piecewise(expr, columns, backend)
    arguments = [compile_expression(argument, columns, backend) for argument in expr.args]
    xp = backend.module
    if isinstance(expr, sympy.Add):
        def add(inputs: Any) -> Any:
            total = arguments[0](inputs)
            for argument in arguments[1:]:
                total = total + argument(inputs)
            return total
        return add
    if isinstance(expr, sympy.Mul):
        def multiply(inputs: Any) -> Any:
            product = arguments[0](inputs)
            for argument in arguments[1:]:
                product = product * argument(inputs)
            return product
        return multiply
    if isinstance(expr, sympy.Pow):
        base, exponent = arguments
        if isinstance(expr.exp, sympy.Integer):
            power = int(expr.exp)
            return lambda inputs: base(inputs) ** power
        return lambda inputs: base(inputs) ** exponent(inputs)
    if isinstance(expr, ProtectedDivision):
        numerator, denominator = arguments
        epsilon = expr.epsilon
        return lambda inputs: _protected_divide(
            backend, numerator(inputs), denominator(inputs), epsilon, inputs[:, 0])
    if isinstance(expr, ite):
        condition, if_true, if_false = arguments
        return lambda inputs: _where(backend, condition(inputs), if_true(inputs),
                                     if_false(inputs), inputs[:, 0])
    relations = {
        sympy.StrictGreaterThan: lambda a, b: a > b, sympy.StrictLessThan: lambda a, b: a < b,
        sympy.GreaterThan: lambda a, b: a >= b, sympy.LessThan: lambda a, b: a <= b,
        sympy.Equality: lambda a, b: a == b, sympy.Unequality: lambda a, b: a != b,
    }
    if type(expr) in relations:
        relation = relations[type(expr)]
        left, right = arguments
        return lambda inputs: _as_array(backend, relation(left(inputs), right(inputs)), inputs)
    if isinstance(expr, (sympy.And, sympy.Or)):
        combine = xp.logical_and if isinstance(expr, sympy.And) else xp.logical_or

        def logical(inputs: Any) -> Any:
            result = _as_array(backend, arguments[0](inputs), inputs)
            for argument in arguments[1:]:
                result = combine(result, _as_array(backend, argument(inputs), inputs))
            return result
        return logical
    if isinstance(expr, sympy.Not):
        return lambda inputs: xp.logical_not(_as_array(backend, arguments[0](inputs), inputs))
    function = backend.functions.get(expr.func)
    if function is not None and len(arguments) == 1:
        (argument,) = arguments
        return lambda inputs: function(_as_array(backend, argument(inputs), inputs))
    raise ValueError(
        f"cannot compile {type(expr).__name__} ({expr}) to {xp.__name__}: a policy may use "
        "+ - * integer powers, pdiv, ite, comparisons, and/or/not, tanh, abs, sin, cos, exp, "
        "log, sqrt, sign, atan."
    )


def _compile_piecewise(expr: sympy.Piecewise, columns: Mapping[str, int],
                       backend: Backend) -> CompiledExpression:
    pieces = [(compile_expression(value, columns, backend),
               compile_expression(condition, columns, backend))
              for value, condition in expr.args]

    def piecewise(inputs: Any) -> Any:
        result: Any = math.nan
        for value, condition in reversed(pieces):
            result = _where(backend, condition(inputs), value(inputs), result, inputs[:, 0])
        return result
    return piecewise


def _as_array(backend: Backend, value: Any, inputs: Any) -> Any:
    if backend.module is np:
        return np.broadcast_to(np.asarray(value), (inputs.shape[0],))
    torch = backend.module
    if isinstance(value, torch.Tensor):
        return value
    dtype = torch.bool if isinstance(value, bool) else inputs.dtype
    return torch.full((inputs.shape[0],), value, dtype=dtype, device=inputs.device)


def torch_policy_module(policy: Policy) -> torch.nn.Module:
    """Return ``policy`` as a ``torch.nn.Module`` (what :meth:`Policy.to_torch` gives)."""
    import torch

    class TorchPolicy(torch.nn.Module):
        """The policy on torch tensors: (n, n_inputs) -> (n, n_actions), dtype preserved."""

        def __init__(self) -> None:
            super().__init__()
            mean, std = policy._input_offsets
            self.register_buffer("mean", torch.as_tensor(mean))
            self.register_buffer("std", torch.as_tensor(std))
            self.register_buffer("low", torch.as_tensor(policy.action_low, dtype=torch.float64))
            self.register_buffer("high", torch.as_tensor(policy.action_high, dtype=torch.float64))
            columns = {name: index for index, name in enumerate(policy.variable_names)}
            backend = torch_backend()
            self.functions = [compile_expression(expr, columns, backend)
                              for expr in policy.expressions]
            self.n_inputs = policy.n_inputs

        def forward(self, observations: torch.Tensor) -> torch.Tensor:
            single = observations.dim() == 1
            inputs = observations[None, :] if single else observations
            if inputs.dim() != 2 or inputs.shape[1] != self.n_inputs:
                raise ValueError(f"observations must have shape (n, {self.n_inputs}), got "
                                 f"{tuple(observations.shape)}.")
            if not inputs.is_floating_point():
                inputs = inputs.to(torch.get_default_dtype())
            dtype = inputs.dtype
            inputs = (inputs - self.mean.to(dtype)) / self.std.to(dtype)
            values = []
            for function in self.functions:
                value = function(inputs)
                if not isinstance(value, torch.Tensor):
                    value = torch.full((inputs.shape[0],), float(value), dtype=dtype,
                                       device=inputs.device)
                values.append(value.to(dtype).expand(inputs.shape[0]))
            outputs = torch.stack(values, dim=1)
            outputs = torch.where(torch.isfinite(outputs), outputs, torch.zeros_like(outputs))
            outputs = torch.clamp(outputs, self.low.to(dtype), self.high.to(dtype))
            return outputs[0] if single else outputs

    return TorchPolicy()
