"""Thread counts and wait policy per workload, chosen by gprl rather than left to library defaults.

A policy search alternates two kinds of work many thousand times per generation: small
element-wise torch operations (the tree interpreter, gathers, reward bookkeeping) and one
large world-model kernel call (:mod:`gprl.models.compiled_kernel`, numba ``prange``).
With the libraries' defaults both run on one shared OpenMP pool whose threads spin while
waiting. On an idle 2-core machine that is fastest, but beside one CPU-bound process the
spinning threads and the lock-step regions tripled a mountain-car generation (1.80 s idle,
5.45 s loaded, measured 2026-12-17 on the 2-core development machine). So, per workload:

* **rollouts** (:func:`rollout_threads`): torch runs single-threaded — its small operations
  gain little from a second thread, and one thread cannot be held up by a busy core;
* **the model kernel** (:func:`kernel_threads`): as many threads as the process may use,
  on numba's ``workqueue`` layer, whose idle workers sleep instead of spinning, so a
  slowed core costs its share of the work and nothing more. Measured the same way:
  2.26 s idle, 2.53 s loaded (×1.12).

``NUMBA_THREADING_LAYER`` and ``GPRL_KERNEL_THREADS`` in the environment override the layer
and the kernel's thread count; ``GPRL_ROLLOUT_THREADS`` the rollouts' torch threads.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["kernel_threads", "rollout_threads", "usable_cores"]

KERNEL_LAYER = "workqueue"


def usable_cores() -> int:
    """CPUs this process may run on (its affinity mask, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _from_environment(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value is None:
        return default
    try:
        count = int(value)
    except ValueError:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.") from None
    if count < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.")
    return count


def kernel_threads() -> int:
    """Threads for one world-model kernel call: ``GPRL_KERNEL_THREADS`` or every usable core."""
    return _from_environment("GPRL_KERNEL_THREADS", usable_cores())


def configure_numba_layer() -> None:
    """Use the sleeping ``workqueue`` layer unless the user chose one (before numba's first launch)."""
    import numba

    if "NUMBA_THREADING_LAYER" not in os.environ:
        numba.config.THREADING_LAYER = KERNEL_LAYER


@contextmanager
def rollout_threads() -> Iterator[None]:
    """Run the enclosed rollouts with ``GPRL_ROLLOUT_THREADS`` torch threads (default 1)."""
    previous = torch.get_num_threads()
    wanted = _from_environment("GPRL_ROLLOUT_THREADS", 1)
    if wanted != previous:
        torch.set_num_threads(wanted)
    try:
        yield
    finally:
        if torch.get_num_threads() != previous:
            torch.set_num_threads(previous)
