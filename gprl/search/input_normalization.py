"""How policy inputs are normalised: training-data statistics, named constants, or given ones.

A policy equation reads ``(x − mean) / std`` of every state variable (at every lag). The
Industrial Benchmark's paper policies read the IB observations normalised by fixed
constants it states (Hein, Udluft & Runkler 2018, caption of Fig. 8: means 55.0, 48.75,
50.53, 49.45, 37.51, 166.33 and standard deviations 28.72, 12.31, 29.91, 29.22, 31.17,
139.44 for p, v, g, h, f, c, "easily calculated from the training data set"). So
``GPRL(normalize_inputs=...)`` takes:

* ``None`` (default): the training data's statistics for history models (the IB, as the
  paper), none for Markov benchmarks;
* ``True`` or ``"data"``: the training data's mean and standard deviation;
* ``False``: the raw values;
* a name the benchmark defines (``"paper"`` for the IB: the constants above);
* a mapping ``{state: (mean, std)}`` over every state variable.

Whatever is chosen is written into the front (``normalization``), so an exported or
evaluated policy reads exactly what the search fed it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

NormalizationSetting = bool | str | Mapping[str, Sequence[float]] | None


def resolve_normalization(setting: NormalizationSetting, *, state_names: Sequence[str], history: int,
                          transitions: Any, benchmark: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(mean, std)`` per state variable (in ``state_names`` order), or None for raw inputs.

    Raises:
        ValueError: an unknown name (the known ones are listed), a mapping that misses or adds a
            state variable, or a mean that is not finite or a std that is not positive.
    """
    if setting is None:
        setting = "data" if history > 0 else False
    if setting is False:
        return None
    if setting is True or setting == "data":
        return np.asarray(transitions.state_mean(), dtype=np.float64), np.asarray(transitions.state_std(), dtype=np.float64)
    if isinstance(setting, str):
        named = dict(getattr(benchmark, "input_normalizations", None) or {})
        if setting not in named:
            known = ", ".join(repr(name) for name in ["data", *named])
            where = f"for {benchmark.id}" if benchmark is not None else "for data of no known benchmark"
            raise ValueError(f"normalize_inputs={setting!r} is not defined {where}; choose {known}, False, "
                             "or give {state: (mean, std)} for every state variable.")
        setting = named[setting]
    if isinstance(setting, Mapping):
        return _given(setting, state_names)
    raise TypeError(f"normalize_inputs must be None, a bool, a name or a mapping {{state: (mean, std)}}, "
                    f"got {type(setting).__name__}.")


def _given(constants: Mapping[str, Sequence[float]], state_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    missing = [name for name in state_names if name not in constants]
    extra = [str(name) for name in constants if name not in state_names]
    if missing or extra:
        raise ValueError(
            "normalize_inputs must give (mean, std) for exactly the state variables "
            f"({', '.join(state_names)})" + (f"; missing: {', '.join(missing)}" if missing else "")
            + (f"; not states: {', '.join(extra)}" if extra else "") + "."
        )
    means, stds = [], []
    for name in state_names:
        pair = constants[name]
        try:
            mean, std = (float(value) for value in pair)
        except (TypeError, ValueError):
            raise ValueError(f"normalize_inputs[{name!r}] must be a pair (mean, std), got {pair!r}.") from None
        if not math.isfinite(mean) or not (math.isfinite(std) and std > 0):
            raise ValueError(f"normalize_inputs[{name!r}] needs a finite mean and a positive finite std, "
                             f"got ({mean}, {std}).")
        means.append(mean)
        stds.append(std)
    return np.asarray(means), np.asarray(stds)
