"""The numpy reference evaluator: what a tree computes, in float64, by the contract.

Every other way of running a tree (the torch interpreter, folded or simplified trees, the
sympy/numpy/torch forms of a policy) is tested or checked against
:func:`evaluate_tree_numpy`. Built-in node names use the contract's definitions, written
out here independently of :mod:`gprl.gp.builtins`, so a mistake in a built-in primitive
cannot hide behind itself; user primitives run their ``Primitive.numpy``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from gprl.expressions.functions import DEFAULT_DIVISION_EPSILON
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import BOOLEAN_TERMINAL_NAMES

if TYPE_CHECKING:
    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = [
    "division_epsilon_of",
    "evaluate_nodes",
    "evaluate_tree_numpy",
    "function_table",
    "is_variable_node",
    "outputs_match",
]


def _protected_divide(a: np.ndarray, b: np.ndarray, epsilon: float) -> np.ndarray:
    safe = np.abs(b) > epsilon
    return np.where(safe, a / np.where(safe, b, 1.0), 1.0)


def _reference_functions(epsilon: float) -> dict[str, Callable[..., np.ndarray]]:
    """The contract's meaning of each built-in node name, independent of builtins.py."""
    return {
        "add": np.add,
        "sub": np.subtract,
        "mul": np.multiply,
        "div": partial(_protected_divide, epsilon=epsilon),
        "tanh": np.tanh,
        "abs": np.abs,
        "if_then_else": np.where,
        "gt": np.greater,
        "lt": np.less,
        "and_": np.logical_and,
        "or_": np.logical_or,
    }


def division_epsilon_of(primitive_set: Any) -> float:
    """The protected-division threshold of a primitive set (the default for None)."""
    return float(getattr(primitive_set, "division_epsilon", DEFAULT_DIVISION_EPSILON))


def function_table(primitive_set: PolicyPrimitiveSet) -> dict[str, Callable[..., Any]]:
    """Numpy function of every node name: user primitives' own, built-ins the contract's."""
    table = {name: primitive.numpy for name, primitive in primitive_set.primitives.items()}
    table.update(_reference_functions(division_epsilon_of(primitive_set)))
    return table


def is_variable_node(node: Any, variable_index: Mapping[str, int]) -> bool:
    """Whether a tree node is one of the variables in ``variable_index``."""
    return node.arity == 0 and not isinstance(node, Constant) and node.name in variable_index


def _terminal_values(node: Any, inputs: np.ndarray, variable_index: Mapping[str, int]) -> np.ndarray:
    n_rows = inputs.shape[0]
    if is_variable_node(node, variable_index):
        return inputs[:, variable_index[node.name]]
    value = node.value
    if node.name in BOOLEAN_TERMINAL_NAMES or isinstance(value, (bool, np.bool_)):
        truth = node.name == "true" if node.name in BOOLEAN_TERMINAL_NAMES else bool(value)
        return np.full(n_rows, truth, dtype=bool)
    if isinstance(value, (int, float, np.number)):
        return np.full(n_rows, float(value))
    raise ValueError(
        f"terminal {node.name!r} (value {value!r}) is neither a variable of the primitive set "
        f"({', '.join(variable_index)}), a constant nor true/false."
    )


def evaluate_tree_numpy(
    tree: Sequence[Any], primitive_set: PolicyPrimitiveSet, inputs: np.ndarray
) -> np.ndarray:
    """Evaluate a tree on many inputs at once, in float64: the semantic ground truth.

    The torch interpreter and the sympy/numpy/torch forms of a policy are tested against
    this function. Built-in node names use the contract's definitions (protected division
    with the set's ``division_epsilon``); user primitives their ``Primitive.numpy``.

    Args:
        tree: a ``PrimitiveTree`` (or any prefix sequence of its nodes).
        primitive_set: gives the variable columns and the user primitives.
        inputs: ``(n, n_variables)``, columns in ``primitive_set.variable_names`` order.

    Returns:
        ``(n,)`` float64 values; a boolean root gives 1.0/0.0.
    """
    inputs = np.asarray(inputs, dtype=np.float64)
    variable_names = tuple(primitive_set.variable_names)
    if inputs.ndim != 2 or inputs.shape[1] != len(variable_names):
        raise ValueError(
            f"inputs must have shape (n, {len(variable_names)}) with columns "
            f"{', '.join(variable_names)}, got shape {inputs.shape}."
        )
    return evaluate_nodes(tree, function_table(primitive_set),
                          {name: i for i, name in enumerate(variable_names)}, inputs)


def evaluate_nodes(tree: Sequence[Any], functions: Mapping[str, Callable[..., Any]],
                   variable_index: Mapping[str, int], inputs: np.ndarray) -> np.ndarray:
    """Evaluate prefix ``tree`` with ``functions`` by node name, without checking ``inputs``."""
    stack: list[np.ndarray] = []
    with np.errstate(all="ignore"):
        for node in reversed(tree):
            if node.arity == 0:
                stack.append(_terminal_values(node, inputs, variable_index))
                continue
            arguments = [stack.pop() for _ in range(node.arity)]
            try:
                function = functions[node.name]
            except KeyError:
                raise ValueError(
                    f"node {node.name!r} is not a primitive of this set "
                    f"({', '.join(sorted(functions))})."
                ) from None
            stack.append(function(*arguments))
    if len(stack) != 1:
        raise ValueError(f"incomplete tree {[node.name for node in tree]}.")
    result = np.broadcast_to(np.asarray(stack[0]), (inputs.shape[0],))
    return result.astype(np.float64)


def outputs_match(reference: np.ndarray, candidate: np.ndarray, *, rtol: float = 1e-9,
                  atol: float = 1e-9) -> bool:
    """Equal where finite (within tolerance) and identical where not (inf sign, nan)."""
    reference_finite = np.isfinite(reference)
    if not np.array_equal(reference_finite, np.isfinite(candidate)):
        return False
    infinite = ~reference_finite
    if infinite.any():
        left, right = reference[infinite], candidate[infinite]
        if not np.all((left == right) | (np.isnan(left) & np.isnan(right))):
            return False
    return bool(np.allclose(reference[reference_finite], candidate[reference_finite],
                            rtol=rtol, atol=atol))
