"""MultiScaleConstantMutation: an example operator plugin for the ``mutation`` role.

It subclasses the paper's :class:`gprl.gp.GaussianConstantMutation` and changes only how
copies are proposed; which copy survives (``select_improvement``) is inherited. It is
registered in ``setup.cfg`` as::

    [options.entry_points]
    gprl.operators =
        multi-scale-constant-mutation = gprl_plugins.mutation:MultiScaleConstantMutation

and chosen with ``GPRL(operators={"mutation": "multi-scale-constant-mutation"})``. The loop
builds it as ``MultiScaleConstantMutation(n_mutation_copies)`` (the ``mutation`` role's
constructor call, see :class:`gprl.gp.MutationOperator`), so every other argument needs a
default.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gprl.gp import Constant, GaussianConstantMutation, PolicyIndividual


class MultiScaleConstantMutation(GaussianConstantMutation):
    """Propose copies at several step sizes: copy ``i`` uses ``scales[i % len(scales)]``.

    The paper's mutation redraws constants as ``z' ~ N(z, (0.1 |z|)^2)``: good for fine
    tuning, slow to move a constant that is off by a factor of ten. Cycling the relative
    sigma through ``scales`` spends some copies on fine steps and some on large jumps, at
    the same number of evaluations.

    Args:
        n_copies: copies proposed per selected individual (``GPRL(n_mutation_copies=...)``).
        scales: relative standard deviations, cycled over the copies.
    """

    name = "multi-scale-constant-mutation"

    def __init__(self, n_copies: int = 10, scales: Sequence[float] = (0.01, 0.1, 1.0)) -> None:
        scales = tuple(float(scale) for scale in scales)
        if not scales or not all(math.isfinite(scale) and scale > 0 for scale in scales):
            raise ValueError(f"scales must be positive finite numbers, got {scales!r}.")
        super().__init__(n_copies, relative_sigma=max(scales))
        self.scales = scales

    def propose(self, individual: PolicyIndividual, rng: np.random.Generator,
                n_copies: int | None = None) -> list[PolicyIndividual]:
        """Return mutated copies (fitness invalid); ``[]`` when there is no constant."""
        count = self.n_copies if n_copies is None else n_copies
        positions = [(t, p) for t, tree in enumerate(individual)
                     for p, node in enumerate(tree) if isinstance(node, Constant)]
        if not positions or count < 1:
            return []
        values = np.array([individual[t][p].value for t, p in positions])
        sigmas = np.array([self.scales[i % len(self.scales)] for i in range(count)])[:, None]
        draws = rng.normal(values, sigmas * np.abs(values), size=(count, len(values)))
        copies = []
        for row in draws:
            copy = individual.copy(keep_fitness=False)
            for (tree_index, position), value in zip(positions, row):
                copy[tree_index][position] = Constant(value)
            copies.append(copy)
        return copies
