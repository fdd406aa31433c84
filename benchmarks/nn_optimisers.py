"""Why CMA-ES trains the NN-policy baseline: what a gradient would see, and random search at the
same number of samples.

The MC and CPB rewards are step functions of the state, so a net's model return is piecewise
constant in its weights. This measures both halves of that argument on one run's own model
and fitness (:meth:`NeuralPolicyBaseline.problem
<gprl.baselines.nn_policy.NeuralPolicyBaseline.problem>`, the problem ``fit`` solves):

* **flatness**: from the CMA-ES solution, the share of random directions in which a small
  step leaves the return exactly unchanged (a finite-difference gradient of zero), for steps
  of 10⁻⁴, 10⁻³ and 10⁻² of the weights' scale, and the median size of the change where
  there is one (a jump of one rollout's failure step, not a slope);
* **search**: the best return CMA-ES finds against random search drawing as many nets from
  CMA-ES's own starting distribution (zero mean, 1/√fan-in per weight).

A run directory with ``config.json``, ``data.parquet`` and ``model`` (``gprl run``'s output)
gives the problem. One JSON line per run::

    gprl run mountain-car --out runs/mc-quick && python benchmarks/nn_optimisers.py runs/mc-quick
    python benchmarks/nn_optimisers.py runs/mc-quick --iterations 50 --directions 50   # a minute
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from gprl.baselines.networks import PolicyBatch
from gprl.baselines.nn_policy import NeuralPolicyBaseline
from gprl.cli.baseline import _run_settings
from gprl.data import Transitions
from gprl.models import load_model
from gprl.search.estimator import GPRL

STEPS = (1e-4, 1e-3, 1e-2)


def scores(run, layout, scaling, vectors: np.ndarray) -> np.ndarray:
    """Model fitness of each weight vector (rows), as the baseline scores them."""
    batch = torch.as_tensor(vectors, dtype=torch.float32, device=run.fitness.device)
    return np.asarray(run.fitness.evaluate_batch(PolicyBatch(layout, batch, scaling), len(vectors)))


def flatness(run, layout, scaling, weights: np.ndarray, n_directions: int, rng: np.random.Generator) -> dict:
    """Share of random unit directions in which a step of each size leaves the fitness unchanged.

    The unmoved net is scored in the same batch as the moved ones: the batched matrix products
    of the nets round differently for other batch sizes, and near a failure threshold that
    rounding alone changes a return (``batch_size_difference``: the unmoved net alone against
    in a batch), which would read as a slope that is not there.
    """
    alone = scores(run, layout, scaling, weights[None])[0]
    scale = np.sqrt(np.mean(weights**2))
    directions = rng.standard_normal((n_directions, len(weights)))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True) / np.sqrt(len(weights))  # unit RMS per weight
    shares, changes, base = {}, {}, alone
    for step in STEPS:
        batch = scores(run, layout, scaling, np.vstack([weights[None], weights[None] + step * scale * directions]))
        base, moved = batch[0], batch[1:]
        shares[f"{step:g}"] = float(np.mean(moved == base))
        changes[f"{step:g}"] = float(np.median(np.abs(moved - base)))
    return {"fitness": float(base), "batch_size_difference": float(base - alone), "unchanged_share": shares,
            "median_absolute_change": changes}


def random_search(run, layout, scaling, n_samples: int, batch: int, sigma0: float, rng: np.random.Generator) -> float:
    """Best fitness among ``n_samples`` nets drawn from CMA-ES's starting distribution."""
    stds = sigma0 / np.sqrt(np.asarray(layout.fan_in(), dtype=np.float64))
    best = -np.inf
    for start in range(0, n_samples, batch):
        count = min(batch, n_samples - start)
        best = max(best, float(scores(run, layout, scaling, rng.standard_normal((count, len(stds))) * stds).max()))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a run directory (config.json, data.parquet, model)")
    parser.add_argument("--iterations", type=int, default=300, help="CMA-ES iterations (the baseline's default)")
    parser.add_argument("--directions", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="also append the JSON line here")
    arguments = parser.parse_args()

    settings = _run_settings(arguments.run)
    data = Transitions.load(arguments.run / "data.parquet")
    model = load_model(arguments.run / "model")
    search = GPRL(**settings.search_options(), progress=False)
    baseline = NeuralPolicyBaseline(n_generations=arguments.iterations, seed=arguments.seed, progress=False)
    started = time.perf_counter()
    baseline.fit(model, data, search)
    cma_seconds = time.perf_counter() - started
    run, layout, scaling = baseline.problem(model, data, search)
    n_samples = int(baseline.history_["iteration"].size) * _popsize(layout.n_parameters)
    rng = np.random.default_rng(arguments.seed)
    started = time.perf_counter()
    random_best = random_search(run, layout, scaling, n_samples, _popsize(layout.n_parameters), baseline.sigma0, rng)
    record = {
        "record": "nn_optimisers",
        "benchmark": settings.benchmark,
        "run": str(arguments.run),
        "n_weights": layout.n_parameters,
        "n_samples": n_samples,
        "cma_es_best": baseline.fitness_,
        "cma_es_seconds": cma_seconds,
        "random_search_best": random_best,
        "random_search_seconds": time.perf_counter() - started,
        "flatness_at_cma_es_solution": flatness(run, layout, scaling, baseline.policy_.parameters, arguments.directions, rng),
    }
    line = json.dumps(record)
    print(line)
    if arguments.out is not None:
        with arguments.out.open("a") as handle:
            handle.write(line + "\n")


def _popsize(n_parameters: int) -> int:
    """CMA-ES's default number of samples per iteration, 4 + ⌊3 ln n⌋."""
    return 4 + int(3 * np.log(n_parameters))


if __name__ == "__main__":
    main()
