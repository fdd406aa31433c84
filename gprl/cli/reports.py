"""Readable summaries of fitted world models (printed by ``gprl fit`` and ``gprl run``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from gprl.envs import make_physics


def model_report(model: Any, data: Any, *, rollout_steps: int = 50, seed: int | None = 0, n_rollouts: int = 500,
                 agreement_starts: int = 50) -> str:
    """Per-variable generalisation errors and, where real physics exists, open-loop rollout errors.

    For the Industrial Benchmark, also whether the model ranks policies as the real plant does
    (:mod:`gprl.model_agreement`, from ``agreement_starts`` branch points; 0 skips it).

    The generalisation set is the 10 % of whole episodes the model never trained or
    early-stopped on (``data.split(seed=model.seed)``). Open-loop rollouts start from its
    non-absorbing states and apply the same i.i.d. uniform actions to model and physics.
    """
    lines = ["one-step generalisation error per variable (relative: RMSE / std of the variable):"]
    errors = getattr(model, "generalisation_errors_", None)
    if isinstance(errors, pd.DataFrame) and len(errors):
        columns = [c for c in ("variable", "rmse", "std", "relative_rmse", "relative_delta_rmse") if c in errors]
        lines.append(errors[columns].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    else:
        lines.append("  (this model reports no generalisation errors)")
    agreement = agreement_report(model, data, n_starts=agreement_starts, seed=seed)
    if agreement is not None:
        lines.append(agreement)
    rollout = open_loop_report(model, data, rollout_steps=rollout_steps, seed=seed, n_rollouts=n_rollouts)
    if rollout is not None:
        lines.append(
            f"\n{rollout_steps}-step open-loop rollout error vs. the real dynamics "
            f"({rollout.attrs['n_rollouts']} held-out start states, random actions):"
        )
        lines.append(rollout.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return "\n".join(lines)


def agreement_report(model: Any, data: Any, *, n_starts: int, seed: int | None) -> str | None:
    """The policy-ranking agreement of a history model with the real IB; None where it does not apply."""
    from gprl.cli.run import known_benchmark

    benchmark = known_benchmark(data.benchmark)
    if n_starts < 1 or benchmark is None or benchmark.kind != "industrial" or not int(getattr(model, "history", 0) or 0):
        return None
    from gprl.model_agreement import policy_agreement

    normalization = {"mean": dict(zip(data.state_names, map(float, data.state_mean()))),
                     "std": dict(zip(data.state_names, map(float, data.state_std())))}
    table, summary = policy_agreement(model, normalization, n_starts=n_starts, seed=seed or 0)
    by_kind = table.groupby("kind", sort=False)[["model_cost", "real_cost", "relative_error"]].median()
    return "\n".join([
        f"\npolicy ranking against the real IB ({summary['n_policies']} policies, {n_starts} branch points, "
        "T = 100; mean cost per step):",
        f"  Spearman rank correlation {summary['spearman']:.3f} (target >= 0.9), median relative error "
        f"{summary['median_relative_error']:.1%} (target <= 5 %)",
        f"  100-step open-loop RMSE: c {summary['rmse_c_step_100']:.3g}, f {summary['rmse_f_step_100']:.3g} "
        f"(mean over the steps: c {summary['rmse_c_mean']:.3g}, f {summary['rmse_f_mean']:.3g})",
        "  medians per kind of policy:",
        by_kind.to_string(float_format=lambda v: f"{v:.4g}"),
    ])


def open_loop_report(
    model: Any, data: Any, *, rollout_steps: int = 50, seed: int | None = 0, n_rollouts: int = 500
) -> pd.DataFrame | None:
    """Open-loop RMSE per variable at steps 1, 10 and ``rollout_steps``; None without real physics."""
    from gprl.models.true_dynamics import open_loop_errors, summarise_open_loop_errors

    if data.history or int(getattr(model, "history", 0) or 0):
        return None
    try:
        physics = make_physics(data.benchmark, **data.env_kwargs)
    except (LookupError, ValueError, TypeError):
        return None
    _, _, generalisation = data.split(seed=getattr(model, "seed", 0) or 0)
    states = generalisation.states[~np.asarray(physics.terminal(generalisation.states), dtype=bool)]
    rng = np.random.default_rng(seed)
    states = states[rng.choice(len(states), size=min(n_rollouts, len(states)), replace=False)]
    errors = open_loop_errors(model, physics, states, rollout_steps, seed=seed)
    steps = tuple(sorted({1, min(10, rollout_steps), rollout_steps}))
    summary = summarise_open_loop_errors(errors, steps=steps)
    std = pd.Series(data.state_std(), index=list(data.state_names))
    summary[f"relative_rmse_step_{rollout_steps}"] = summary[f"rmse_step_{rollout_steps}"] / summary["variable"].map(std)
    summary.attrs["n_rollouts"] = len(states)
    return summary
