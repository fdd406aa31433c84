"""Policies: sympy expressions as callables on observations, and their input normalisation.

:class:`Policy` is what a search returns and a front file stores; its numpy, torch and
LaTeX forms are all derived from its sympy expressions.
"""

from gprl.policy.normalization import Normalization
from gprl.policy.policy import Policy

__all__ = ["Normalization", "Policy"]
