"""MultiScaleConstantMutation: an example operator plugin for the ``mutation`` role.

It subclasses the paper's :class:`gprl.gp.GaussianConstantMutation` and changes only the step
size of each proposed copy (``copy_sigmas``); proposing and picking the survivor are inherited. It is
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

from gprl.gp import GaussianConstantMutation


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

    def copy_sigmas(self, n_copies: int) -> np.ndarray:
        """Copy i draws with the relative sigma ``scales[i % len(scales)]``."""
        return np.array([self.scales[i % len(self.scales)] for i in range(n_copies)])[:, None]
