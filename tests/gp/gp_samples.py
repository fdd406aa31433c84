"""Shared samples for the tests of gprl.gp: trees from text, random typed trees, input rows.

Imported by the test modules next to it (``from gp_samples import ...``): the random tree
generator and the edge-case rows are what the tests of the reference evaluator, folding,
the sympy bridge, auto-cancellation and cache keys all check their rewrites on.
"""

from __future__ import annotations

import numpy as np
import sympy
from deap import gp

from gprl.expressions import variable_symbol
from gprl.gp.individual import tree_from_prefix_string
from gprl.gp.primitive import Constant, Primitive
from gprl.gp.primitive_set import default_primitive_set

VARIABLES = ("x", "y", "v")
PRIMITIVE_SET = default_primitive_set(VARIABLES)
X, Y, V = (variable_symbol(name) for name in VARIABLES)


def tree(text: str, primitive_set=PRIMITIVE_SET) -> gp.PrimitiveTree:
    return tree_from_prefix_string(text, primitive_set)


def inputs(seed: int = 0, n: int = 200) -> np.ndarray:
    """Random states plus rows where protected division and comparisons are on the edge."""
    rng = np.random.default_rng(seed)
    random = rng.normal(scale=3.0, size=(n, len(VARIABLES)))
    edges = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1e-7, -1e-7, 0.0], [2.0, 2.0, -2.0],
                      [-1.0, 1.0, 5e-7]])
    return np.vstack([random, edges])


# A seeded generator of typed trees that likes the hard cases: near-zero constants and
# denominators, repeated variables (x - x), if/comparisons and boolean constants.
_FLOAT_FUNCTIONS = ("add", "sub", "mul", "div", "tanh", "abs", "if_then_else")
_BOOL_FUNCTIONS = ("gt", "lt", "and_", "or_")
_CONSTANTS = (0.0, 1.0, -1.0, 2.0, 0.5, 1e-7, -3.25, 1e-6)


def random_tree(rng: np.random.Generator, depth: int, output_type: type = float,
                primitive_set=PRIMITIVE_SET) -> list:
    mapping = primitive_set.pset.mapping
    if output_type is bool:
        if depth == 0 or rng.random() < 0.15:
            return [mapping["true" if rng.random() < 0.5 else "false"]]
        name = _BOOL_FUNCTIONS[rng.integers(len(_BOOL_FUNCTIONS))]
        argument_type = float if name in ("gt", "lt") else bool
        return [mapping[name], *random_tree(rng, depth - 1, argument_type, primitive_set),
                *random_tree(rng, depth - 1, argument_type, primitive_set)]
    if depth == 0 or rng.random() < 0.25:
        if rng.random() < 0.35:
            value = (_CONSTANTS[rng.integers(len(_CONSTANTS))] if rng.random() < 0.6
                     else rng.uniform(-20, 20))
            return [Constant(value)]
        return [mapping[VARIABLES[rng.integers(len(VARIABLES))]]]
    name = _FLOAT_FUNCTIONS[rng.integers(len(_FLOAT_FUNCTIONS))]
    node = mapping[name]
    nodes = [node]
    for argument_type in node.args:
        nodes += random_tree(rng, depth - 1, argument_type, primitive_set)
    return nodes


def random_trees(seed: int, count: int, max_depth: int = 4) -> list[gp.PrimitiveTree]:
    rng = np.random.default_rng(seed)
    return [gp.PrimitiveTree(random_tree(rng, int(rng.integers(0, max_depth + 1))))
            for _ in range(count)]


def sympy_values(expr: sympy.Expr, rows: np.ndarray) -> np.ndarray:
    """Evaluate through sympy itself, by substitution, as an independent check."""
    values = []
    for row in rows:
        substituted = expr.subs({X: sympy.Float(row[0]), Y: sympy.Float(row[1]),
                                 V: sympy.Float(row[2])})
        values.append(float(substituted))
    return np.array(values)


def sine(**overrides) -> Primitive:
    """A user primitive ``sin`` (complexity 3), with any field overridden to break it."""
    fields = dict(name="sin", input_types=(float,), output_type=float, numpy=np.sin,
                  torch=lambda a: a.sin(), sympy=sympy.sin, complexity=3)
    fields.update(overrides)
    return Primitive(**fields)
