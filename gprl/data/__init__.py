"""Batch data: the Transitions a world model learns from, how they are collected, kept and sampled.

* :mod:`gprl.data.transitions`: the :class:`Transitions` value (its schema, accessors,
  history windows, subsets and splits);
* :mod:`gprl.data.validation`: the checks every table passes, with errors that name the
  column and row;
* :mod:`gprl.data.io`: CSV (with a ``.meta.json`` sidecar) and Parquet files;
* :mod:`gprl.data.columns` and :mod:`gprl.data.benchmark_check`: tables from other tools
  (a :class:`ColumnLayout` selects their columns) and data checked against their benchmark;
* :mod:`gprl.data.collect` and :mod:`gprl.data.protocols`: random-action data from a
  benchmark, following the paper's protocols; :mod:`gprl.data.portable` collects them with
  the same bits on any x86 CPU (what a committed model needs when its data are collected again);
* :mod:`gprl.data.start_states`: the one start-state sampler of the search and the
  evaluation.
"""

from __future__ import annotations

from gprl.data.collect import IB_SETPOINTS, collect_transitions
from gprl.data.columns import ColumnLayout
from gprl.data.io import FORMAT_NAME, FORMAT_VERSION
from gprl.data.protocols import ACTION_PROCESSES
from gprl.data.start_states import START_STATE_PROTOCOLS, sample_start_states
from gprl.data.transitions import Transitions

__all__ = [
    "ACTION_PROCESSES",
    "ColumnLayout",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "IB_SETPOINTS",
    "START_STATE_PROTOCOLS",
    "Transitions",
    "collect_transitions",
    "sample_start_states",
]
