"""Mountain car: GPRL's Pareto fronts of policy equations, on the model and on the real dynamics.

The paper's mountain-car table (Hein, Udluft & Runkler 2018): from 10,000 random-action
transitions, learn a world model, evolve policy equations on it and report, per complexity,
the median return over independent runs. The paper finds that policies of complexity 1 to 3
already reach the goal (π = ρ̇ is the classic one) and that the median penalty is about 41.8
from complexity 5 on. Returns here are discounted sums of −1 per step until the goal
(γ = 0.985, T = 200), so the paper's penalty 41.8 is a return of −41.8.

Run it::

    python examples/mountain_car_fronts.py                      # the paper's settings (hours)
    python examples/mountain_car_fronts.py --seeds 0 --n-generations 20
    python examples/mountain_car_fronts.py --quick --out /tmp/mc  # a smoke test (seconds)

Results go to ``runs/examples/mountain_car_fronts`` unless ``--out`` says otherwise; see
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


# Defaults from the one settings table (gprl.settings), as `gprl run mountain-car --scale paper`.
PAPER = paper_defaults("gprl/MountainCar-v0")


@dataclass(frozen=True)
class MountainCarFronts(FrontsConfig):
    """Mountain car: Pareto fronts of policy equations on the model and on the real dynamics.

    Every field and its help is :class:`_common.FrontsConfig`'s; these are the defaults here.

    Attributes:
        population_size: GP individuals per generation (the paper's 100).
        horizon: steps per rollout, T (the paper's 200).
    """

    env_id: str = PAPER.benchmark
    population_size: int = PAPER.population_size
    n_generations: int = PAPER.n_generations
    n_start_states: int = PAPER.n_start_states
    start_states: StartStates = PAPER.start_states
    horizon: int = get_benchmark(PAPER.benchmark).checked_horizon(PAPER.horizon)
    n_eval_start_states: int = PAPER.n_eval_start_states
    eval_start_states: StartStates = "initial"


QUICK = quick_sizes("gprl/MountainCar-v0")


def main(argv: Sequence[str] | None = None) -> pd.DataFrame:
    """Run every seed, write the results, print the summary; returns the summary table."""
    config, out = parse_config(
        MountainCarFronts, argv, quick=QUICK, default_out=Path("runs/examples/mountain_car_fronts")
    )
    return run_experiment(config, out, title="Mountain car")


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    main()
