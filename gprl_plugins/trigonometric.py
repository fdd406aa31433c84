"""trigonometric_primitive_set: an example primitive-set plugin adding ``sin`` and ``cos``.

A primitive-set plugin is a function ``f(variable_names) -> PolicyPrimitiveSet``. This one
starts from the paper's set and adds two :class:`gprl.gp.Primitive` nodes, each with its
numpy form (used to check it and to evaluate), torch form (batched fitness) and sympy form
(simplification and export). It is registered in ``setup.cfg`` as::

    [options.entry_points]
    gprl.primitives =
        trigonometric = gprl_plugins.trigonometric:trigonometric_primitive_set

and chosen with ``GPRL(primitives="trigonometric")``. Angles are natural inputs of the
cart-pole and pendulum tasks; ``sin``/``cos`` are smooth and bounded, so they are finite on
every input, as a primitive must be.

The front-format grammar (``front.json``) has no ``sin`` or ``cos``: a front whose policies
use them works in memory (call, export to numpy/torch/LaTeX) but cannot be saved as
``front.json``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import sympy
import torch

from gprl.gp import PolicyPrimitiveSet, Primitive, default_primitive_set

#: Complexity of one node, as the paper's tanh and abs (4).
TRIGONOMETRIC_COMPLEXITY = 4

# numpy ufuncs, torch builtins and sympy classes pickle by reference, so the set can be
# sent to worker processes of a parallel fitness map.
SINE = Primitive("sin", (float,), float, np.sin, torch.sin, sympy.sin, TRIGONOMETRIC_COMPLEXITY)
COSINE = Primitive("cos", (float,), float, np.cos, torch.cos, sympy.cos, TRIGONOMETRIC_COMPLEXITY)


def trigonometric_primitive_set(variable_names: Sequence[str]) -> PolicyPrimitiveSet:
    """The paper's primitive set over ``variable_names`` plus ``sin`` and ``cos``."""
    primitive_set = default_primitive_set(variable_names)
    for primitive in (SINE, COSINE):
        primitive_set.add_primitive(primitive)
    primitive_set.validate()
    return primitive_set
