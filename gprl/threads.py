"""Thread counts and wait policy per workload, chosen by gprl rather than left to library defaults.

A policy search alternates, thousands of times per generation, small element-wise torch
operations (the tree interpreter, gathers, reward bookkeeping) with one large world-model
kernel call (:mod:`gprl.models.compiled_kernel`, numba ``prange``). Both pay for two
threads on an idle machine, but with the libraries' defaults their OpenMP threads *spin*
while they wait: beside one CPU-bound process a late-generation cart-pole paper generation
went from 6.5 s to 17–19 s (measured 2026-12-17, 2-core AVX2 machine, ``gprl bench``'s
late population). Waiting without spinning fixes it at the root:

* **shared, passive pool** (the default): ``import gprl`` sets ``GOMP_SPINCOUNT=0``
  before torch loads OpenMP, the model kernel runs on numba's ``omp`` layer (the same
  pool as torch), and rollouts keep torch's thread count: 6.4–7.0 s idle, 9.6–9.8 s
  beside a busy process (×1.5);
* **isolated pools** (when torch was imported before gprl, so OpenMP already spins): the
  kernel runs on numba's ``workqueue`` layer, whose workers sleep, on every usable core,
  and rollouts run torch single-threaded: 9.2 s idle, 10.0–10.3 s loaded (×1.1).

A spin or wait setting the user gave (``GOMP_SPINCOUNT``, ``OMP_WAIT_POLICY``) is kept.
``NUMBA_THREADING_LAYER``, ``GPRL_KERNEL_THREADS`` and ``GPRL_ROLLOUT_THREADS`` override the
kernel's layer, the kernel's thread count and the rollouts' torch threads.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from gprl.limits import environment_count

__all__ = ["THREAD_VARIABLES", "kernel_threads", "passive_pool", "prefer_passive_waiting", "rollout_threads",
           "usable_cores"]

#: every thread pool's size setting; a worker process given k cores sets all of them to k before torch loads
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "GPRL_KERNEL_THREADS",
                    "GPRL_ROLLOUT_THREADS")

_SPIN_SETTINGS = ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")
_passive: bool | None = None  # decided once, by prefer_passive_waiting()


def prefer_passive_waiting() -> bool:
    """Make OpenMP threads sleep while waiting, if it is not too late; whether they will.

    Called by ``import gprl``. OpenMP reads its settings when torch loads it, so this works
    only before the first ``import torch``; a setting the user made is respected.
    """
    global _passive
    if _passive is None:
        if any(name in os.environ for name in _SPIN_SETTINGS):
            _passive = (os.environ.get("GOMP_SPINCOUNT", "").strip() == "0"
                        or os.environ.get("OMP_WAIT_POLICY", "").strip().upper() == "PASSIVE")
        elif "torch" in sys.modules:
            _passive = False
        else:
            os.environ["GOMP_SPINCOUNT"] = "0"
            _passive = True
    return _passive


def passive_pool() -> bool:
    """Whether torch's OpenMP threads sleep while waiting (so the kernel may share their pool)."""
    return prefer_passive_waiting()


def usable_cores() -> int:
    """CPUs this process may run on (its affinity mask, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _from_environment(name: str, default: int) -> int:
    return environment_count(name, default)


def kernel_threads() -> int:
    """Threads for one world-model kernel call: torch's count on the shared pool, else every core."""
    import torch

    return _from_environment("GPRL_KERNEL_THREADS", torch.get_num_threads() if passive_pool() else usable_cores())


def configure_numba_layer() -> None:
    """Pick numba's layer before its first launch: ``omp`` on a passive pool, else ``workqueue``."""
    import numba

    if "NUMBA_THREADING_LAYER" not in os.environ:
        numba.config.THREADING_LAYER = "omp" if passive_pool() else "workqueue"


@contextmanager
def rollout_threads() -> Iterator[None]:
    """Run the enclosed rollouts with ``GPRL_ROLLOUT_THREADS`` torch threads (default: torch's
    own count on a passive pool, else 1)."""
    import torch

    previous = torch.get_num_threads()
    wanted = _from_environment("GPRL_ROLLOUT_THREADS", previous if passive_pool() else 1)
    if wanted != previous:
        torch.set_num_threads(wanted)
    try:
        yield
    finally:
        if torch.get_num_threads() != previous:
            torch.set_num_threads(previous)
