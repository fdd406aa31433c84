"""Cart-pole balancing: GPRL's Pareto fronts of policy equations, on the model and for real.

The paper's cart-pole table (Hein, Udluft & Runkler 2018): from 10,000 random-action
transitions (100 trajectories of 100 steps), learn a world model, evolve policy equations on
it with a population of 1000 for 1000 generations, and report per complexity the median
return over 10 runs. The paper's NN policy scores a penalty of 27.1 and GPRL's median is at
most 27.5 from complexity 13 on. Rewards are 0 near the centre, -0.1 elsewhere and -1 for
every step after a failure (gamma = 0.97, T = 100), so a penalty of 27.5 is a return of -27.5.

Start states: those numbers are only reachable from states drawn from the batch data (many
of which have already failed), not from the benchmark's start distribution, so both the
search and the evaluation draw start states from the data here (docs/benchmarks.md §5); pass
``--start-states initial --eval-start-states initial`` for the other reading.

Run it::

    python examples/cart_pole_fronts.py                      # the paper's settings (days on a laptop)
    python examples/cart_pole_fronts.py --seeds 0 --population-size 200 --n-generations 30
    python examples/cart_pole_fronts.py --quick --out /tmp/cpb  # a smoke test (seconds)

Results go to ``runs/examples/cart_pole_fronts`` unless ``--out`` says otherwise; see
``_common.py`` for the files.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from gprl import get_benchmark

from _common import FrontsConfig, StartStates, paper_defaults, parse_config, quick_sizes, run_experiment


# Defaults from the one settings table (gprl.settings), as `gprl run cart-pole --scale paper`.
PAPER = paper_defaults("gprl/CartPole-v0")


@dataclass(frozen=True)
class CartPoleFronts(FrontsConfig):
    """Cart-pole balancing: Pareto fronts of policy equations on the model and on the real dynamics.

    Every field and its help is :class:`_common.FrontsConfig`'s; these are the defaults here.

    Attributes:
        population_size: GP individuals per generation (the paper's 1000).
        horizon: steps per rollout, T (the paper's 100).
    """

    env_id: str = PAPER.benchmark
    population_size: int = PAPER.population_size
    n_generations: int = PAPER.n_generations
    n_start_states: int = PAPER.n_start_states
    start_states: StartStates = PAPER.start_states
    horizon: int = get_benchmark(PAPER.benchmark).checked_horizon(PAPER.horizon)
    n_eval_start_states: int = PAPER.n_eval_start_states
    eval_start_states: StartStates = "data"


QUICK = quick_sizes("gprl/CartPole-v0")


def main(argv: Sequence[str] | None = None) -> pd.DataFrame:
    """Run every seed, write the results, print the summary; returns the summary table."""
    config, out = parse_config(
        CartPoleFronts, argv, quick=QUICK, default_out=Path("runs/examples/cart_pole_fronts")
    )
    return run_experiment(config, out, title="Cart-pole balancing")


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    main()
