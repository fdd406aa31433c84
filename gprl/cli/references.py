"""Reference points printed beside every front, so a reader sees at once whether it is good.

On the same start states as the front: the zero action, the benchmark's simple controllers
(its registry entry's ``reference_policies``: bang-bang for mountain car, a saturated LQR for
cart-pole), and, where some start states are already absorbed, the *floor*: the return no
policy can beat because those starts keep their absorbing reward (86 % of CPB's data rows have
failed, a floor of 27.37 -- above the paper's 27.1 for its NN). The paper's own numbers follow.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from gprl.data.start_states import sample_start_states
from gprl.front import ParetoFront
from gprl.policy import Policy


def reference_policies(front: ParetoFront, benchmark: Any) -> dict[str, Policy]:
    """The zero action and the benchmark's reference controllers over the front's inputs."""
    options = {"action_low": front.action_low, "action_high": front.action_high, "history": front.history,
               "normalization": front.normalization, "division_epsilon": front.division_epsilon,
               "action_names": front.actions}
    policies = {"zero action": Policy.from_strings(["0"] * len(front.actions), front.variables, **options)}
    if front.normalization is None:  # the controllers are written over raw states
        for name, expressions in benchmark.reference_policies.items():
            policies[name] = Policy.from_strings(list(expressions), front.variables, **options)
    return policies


def return_floor(benchmark: Any, physics: Any, *, protocol: str, n: int, seed: int, transitions: Any,
                 horizon: int, gamma: float) -> float | None:
    """The best return any policy can get from the start states ``evaluate`` draws with ``seed``:
    absorbed starts keep their reward, live ones earn at most ``max_reward`` a step. None where
    no start is absorbed (then the bound says nothing)."""
    if physics is None or getattr(physics, "max_reward", None) is None:
        return None
    starts = sample_start_states(protocol, n=n, rng=np.random.default_rng(seed), physics=physics,
                                 transitions=transitions, history=0)
    absorbed = np.asarray(physics.terminal(starts), dtype=bool).reshape(-1)
    if not absorbed.any():
        return None
    discount = float(np.sum(gamma ** np.arange(horizon, dtype=np.float64)))
    rewards = np.asarray(physics.reward(starts), dtype=np.float64).reshape(-1)
    per_start = np.where(absorbed, rewards, physics.max_reward) * discount
    return float(per_start.mean())


def reference_lines(table: pd.DataFrame, benchmark: Any) -> list[str]:
    """Readable lines: each reference's real return per protocol, the floor, the paper's numbers."""
    lines = []
    for name, group in table.groupby("policy", sort=False):
        values = ", ".join(f"{row.real_return:.4g} ({row.start_states} starts)" for row in group.itertuples())
        lines.append(f"  {name}: {values}")
    paper = benchmark.paper_numbers
    if paper:
        unit = "cost per step" if benchmark.per_step else "penalty"
        parts = [f"NN policy {paper['nn_policy_penalty']:g}"] if "nn_policy_penalty" in paper else []
        if "gprl_median_penalty" in paper:
            parts.append(f"GPRL median {paper['gprl_median_penalty']:g} from complexity {paper['gprl_from_complexity']:g}")
        lines.append(f"  the paper ({unit}, on its own model and data): {', '.join(parts)}")
    return lines
