"""Resuming a symbolic regression on data that differ from its checkpoint's by rounding only.

A regression checkpoint holds a digest of its data, so that it resumes only on the same
data. The SR baseline's data D̂ are the NN policy's trajectories on the world model, and
torch's float32 kernels round differently on different CPUs (AVX2, AVX-512): D̂ computed again
on another machine differs in the last bits, which 100 model steps grow to about 1e-8 in the
regression errors (measured: 3.6e-8 relative between an AVX-512 and an AVX2 EPYC, for the
IB's ``delta_v`` search at generation 900). The digest then refuses a resume that would give
the same search.

So when the data's digest is the only difference, the checkpoint's hall of fame is scored on
the new data. If every entry's error agrees within ``rtol`` the search goes on with the new
data: the values it carries (population, hall of fame, cache) differ from theirs on the new
data by less than that, and its next checkpoint records the new digest. Otherwise the resume
is refused, naming the largest difference: those are other data.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from gprl.gp.individual import tree_from_prefix_string
from gprl.search.checkpoint import check_checkpoint, checksum

logger = logging.getLogger(__name__)

__all__ = ["DATA_RTOL", "adopt_rounded_data"]

#: The largest relative difference of a hall-of-fame error that counts as rounding (30 times
#: the one measured between CPUs; other data differ by far more).
DATA_RTOL = 1e-6


def adopt_rounded_data(state: Mapping[str, Any], wanted: Mapping[str, Any], fitness: Any, primitive_set: Any,
                       path: str, *, rtol: float = DATA_RTOL) -> Mapping[str, Any]:
    """``state`` as is if it was written on these data; else, if its hall of fame scores the same
    on them within ``rtol``, a copy that records their digest (so that ``restore`` accepts it).

    Args:
        wanted: the resuming run's checkpoint parameters (``regression.data_sha256`` the new digest).
        fitness: the run's :class:`~gprl.regression.fitness.RegressionError` on the new data.

    Raises:
        ValueError: the checkpoint is damaged or of another search (as ``restore`` says), or its
            hall of fame scores differently on these data.
    """
    saved_parameters = state.get("search_parameters")
    saved = saved_parameters.get("regression") if isinstance(saved_parameters, dict) else None
    new_digest = wanted["regression"]["data_sha256"]
    if not isinstance(saved, dict) or saved.get("data_sha256") in (None, new_digest):
        return state
    as_saved = {**wanted, "regression": {**wanted["regression"], "data_sha256": saved["data_sha256"]}}
    check_checkpoint(state, as_saved, path, max_fitness=None)  # intact, and the same search but for the data
    difference = _largest_difference(state, fitness, primitive_set, path)
    if not difference < rtol:
        raise ValueError(
            f"checkpoint {path} is of a regression on other data: its hall of fame scores up to {difference:.3g} "
            f"relative differently on the data given (rounding between CPUs stays below {rtol:g}); resume on the "
            "original data or delete the checkpoint to start afresh.")
    logger.warning("checkpoint %s was written on data with another digest (%s…, these are %s…), but its hall of "
                   "fame scores the same on them within %.2g (tolerance %g): the search goes on with these data "
                   "(errors it cached on the old ones are computed again).",
                   path, str(saved["data_sha256"])[:12], new_digest[:12], difference, rtol)
    adopted = {**state, "search_parameters": {**saved_parameters, "regression": {**saved, "data_sha256": new_digest}}}
    if "checksum" in state:
        adopted["checksum"] = checksum(adopted)
    return adopted


def _largest_difference(state: Mapping[str, Any], fitness: Any, primitive_set: Any, path: str) -> float:
    """The largest relative difference between the hall of fame's stored errors and its errors
    on ``fitness``'s data (inf where only one of them is finite)."""
    try:
        entries = state["hall_of_fame"]["entries"]
        trees = [tree_from_prefix_string(entry["trees"][0], primitive_set) for entry in entries]
        stored = np.array([-float(entry["fitness"]) for entry in entries])
    except (LookupError, TypeError, ValueError) as error:
        raise ValueError(f"checkpoint {path} holds no readable hall of fame ({type(error).__name__}: "
                         f"{str(error)[:120]}); delete it to start afresh.") from None
    if not trees:
        return math.inf  # nothing to compare the data by
    errors, _ = fitness.errors(trees)
    finite = np.isfinite(stored)
    if (finite != np.isfinite(errors)).any():
        return math.inf
    if not finite.any():
        return 0.0
    return float(np.max(np.abs(errors[finite] - stored[finite]) / np.maximum(np.abs(stored[finite]), 1e-300)))
