"""The timers ``gprl bench`` and ``benchmarks/`` share: matmul peak, world-model steps per
second, and the naive DEAP evaluation every speed-up is measured against.

Policy search spends most of its time in ``model.step`` on large batches (every policy of a
generation rolled out from every start state), so the number that matters is rows per
second of one model step, and how close the model's arithmetic gets to what the machine's
matrix multiply can do. Every function returns plain numbers in a dict, ready to be written
as one JSON line.
"""

from __future__ import annotations

import logging
import platform
import time
from typing import Any

import numpy as np
import torch

logger = logging.getLogger(__name__)


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    """Best float32 GFLOP/s of an ``(n, n) @ (n, n)`` torch matmul over ``repeats`` runs."""
    if n < 1 or repeats < 1:
        raise ValueError(f"n and repeats must be positive, got n={n!r}, repeats={repeats!r}.")
    generator = torch.Generator().manual_seed(0)
    left = torch.randn(n, n, generator=generator)
    right = torch.randn(n, n, generator=generator)
    out = torch.empty(n, n)
    torch.mm(left, right, out=out)  # warm-up: thread pool, page faults
    best = min(_seconds(lambda: torch.mm(left, right, out=out)) for _ in range(repeats))
    return 2.0 * n**3 / best / 1e9


def model_step_rows_per_second(
    model: Any,
    n_rows: int = 10**6,
    repeats: int = 5,
    *,
    seed: int | None = 0,
    peak_gflops: float | None = None,
) -> dict[str, Any]:
    """Time ``model.step`` on ``n_rows`` random rows.

    States are drawn around the model's training-data input statistics when it has them
    (``input_mean_``/``input_std_``), else standard normal; actions uniformly within the
    action bounds. History models get windows of that shape.

    Returns:
        ``n_rows``, ``seconds_per_step`` (best of ``repeats``), ``median_seconds_per_step``,
        ``rows_per_second``, ``flops_per_row`` (2 × the nets' weights, when the model says),
        ``achieved_gflops`` and ``fraction_of_matmul_peak`` (against ``peak_gflops``,
        measured with :func:`matmul_gflops` when not given), and ``n_threads``.
    """
    if n_rows < 1 or repeats < 1:
        raise ValueError(f"n_rows and repeats must be positive, got n_rows={n_rows!r}, repeats={repeats!r}.")
    states, actions = _random_batch(model, n_rows, np.random.default_rng(seed))
    with torch.no_grad():  # not inference_mode: its tensors would poison the kernel buffers
        model.step(states, actions)  # warm-up: scratch buffers, thread pool
        times = [_seconds(lambda: model.step(states, actions)) for _ in range(repeats)]
    best = min(times)
    flops_per_row = getattr(model, "flops_per_row", None)
    result: dict[str, Any] = {
        "n_rows": int(n_rows),
        "seconds_per_step": best,
        "median_seconds_per_step": float(np.median(times)),
        "rows_per_second": n_rows / best,
        "flops_per_row": flops_per_row,
        "achieved_gflops": None,
        "matmul_gflops": None,
        "fraction_of_matmul_peak": None,
        "n_threads": torch.get_num_threads(),
    }
    if flops_per_row:
        peak = matmul_gflops() if peak_gflops is None else float(peak_gflops)
        achieved = flops_per_row * n_rows / best / 1e9
        result.update(achieved_gflops=achieved, matmul_gflops=peak, fraction_of_matmul_peak=achieved / peak)
    return result


def bench_model_step(
    model: Any = None,
    *,
    benchmark: str = "gprl/CartPole-v0",
    n_transitions: int = 10_000,
    n_rows: int = 10**6,
    repeats: int = 5,
    seed: int | None = 0,
    hidden_sizes: tuple[int, ...] = (10, 10, 10),
) -> dict[str, Any]:
    """Benchmark a model step; trains a paper-sized MLP world model first when none is given.

    Without ``model``, collects ``n_transitions`` random-action transitions of
    ``benchmark`` (10,000 as in the paper) and fits ``MLPWorldModel(hidden_sizes=...)``
    on them, reporting the fit time too.

    Returns:
        The :func:`model_step_rows_per_second` numbers plus ``benchmark``, ``model``,
        ``fit_seconds`` (``None`` for a given model), ``matmul_gflops``, the torch version
        and the CPU.
    """
    fit_seconds = None
    if model is None:
        from gprl.data import collect_transitions
        from gprl.models.mlp import MLPWorldModel

        transitions = collect_transitions(benchmark, n_transitions, seed=seed)
        started = time.perf_counter()
        model = MLPWorldModel(hidden_sizes=hidden_sizes, seed=seed).fit(transitions)
        fit_seconds = time.perf_counter() - started
        logger.info("fitted %r on %d transitions in %.1f s", model, n_transitions, fit_seconds)
    else:
        benchmark = getattr(model, "benchmark", None)
    peak = matmul_gflops()
    result = model_step_rows_per_second(model, n_rows, repeats, seed=seed, peak_gflops=peak)
    return {
        "benchmark": benchmark,
        "model": repr(model),
        "kernel_backend": getattr(model, "kernel_backend_", None),
        "fit_seconds": fit_seconds,
        **result,
        "matmul_gflops": peak,
        "torch_version": torch.__version__,
        "processor": platform.processor() or platform.machine(),
    }


def _seconds(function: Any) -> float:
    started = time.perf_counter()
    function()
    return time.perf_counter() - started


def _random_batch(model: Any, n_rows: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    n_states, n_actions = len(model.state_names), len(model.action_names)
    # MLP-style models keep input statistics, history models observation statistics.
    mean = getattr(model, "input_mean_", getattr(model, "observation_mean_", None))
    std = getattr(model, "input_std_", getattr(model, "observation_std_", None))
    if mean is not None and std is not None:
        states = rng.normal(mean[:n_states], std[:n_states], size=(n_rows, n_states))
    else:
        states = rng.standard_normal((n_rows, n_states))
    history = int(getattr(model, "history", 0) or 0)
    if history:
        states = np.repeat(states[:, None, :], history, axis=1)
    actions = rng.uniform(model.action_low, model.action_high, size=(n_rows, n_actions))
    dtype = getattr(model, "dtype", torch.float32)
    device = getattr(model, "device", torch.device("cpu"))
    return (
        torch.as_tensor(states, dtype=dtype, device=device),
        torch.as_tensor(actions, dtype=dtype, device=device),
    )


def naive_deap_seconds_per_rollout(
    model: Any, primitive_set: Any, individuals: list[Any], starts: np.ndarray, horizon: int, gamma: float
) -> dict[str, Any]:
    """Seconds per rollout of the naive DEAP approach, from a timed sample.

    ``deap.gp.compile`` per tree, then one start state and one model call at a time, the
    action clipped to the model's bounds and an absorbing state's reward repeated to the
    horizon: what a straightforward DEAP program does, and the reference for gprl's speed-up.
    """
    from deap import gp

    discounts = gamma ** np.arange(horizon)
    low, high = float(model.action_low[0]), float(model.action_high[0])
    started = time.perf_counter()
    with torch.no_grad():
        for individual in individuals:
            policy = gp.compile(individual[0], primitive_set.pset)
            for start in starts:
                state = torch.as_tensor(start, dtype=torch.float32).unsqueeze(0)
                total = 0.0
                for step in range(horizon):
                    with np.errstate(all="ignore"):
                        action = float(np.clip(policy(*state[0].tolist()), low, high))
                    state, reward, terminal = model.step(state, torch.tensor([[action]]))
                    total += discounts[step] * float(reward[0])
                    if bool(terminal[0]):  # absorbing: the reward repeats to the horizon
                        total += float(reward[0]) * discounts[step + 1 :].sum()
                        break
    seconds = time.perf_counter() - started
    n_rollouts = len(individuals) * len(starts)
    return {"seconds_per_rollout": seconds / n_rollouts, "individuals": len(individuals),
            "start_states": len(starts), "seconds": seconds}

