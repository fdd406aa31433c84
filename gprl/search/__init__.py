"""Policy search: the GPRL estimator, its generation loop and the batched model-return fitness."""
