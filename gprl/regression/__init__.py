"""Symbolic regression on GPRL's GP engine: the paper's SR baseline, as a scikit-learn estimator."""

from gprl.regression.estimator import SymbolicRegressor

__all__ = ["SymbolicRegressor"]
