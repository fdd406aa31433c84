"""The paper's neural-network policy baseline, trained on the world model by CMA-ES.

"To yield comparable results we always trained the weights of this policy by model-based RL
on the very same world models as applied for GPRL" (Hein, Udluft & Runkler 2018, §4). Here
the same means the same object: the net is scored by the fitness function of a GPRL run
built from the same settings -- its start states, horizon, discount, per-step averaging and
policy inputs -- through :meth:`ModelReturn.evaluate_batch
<gprl.search.fitness.ModelReturn.evaluate_batch>`, a whole CMA-ES population at once.

Why CMA-ES (the paper does not say how its nets were trained): the MC and CPB rewards are
step functions of the state (−1 until the goal; 0 or −1 by the failure region), so the return
is piecewise constant in the weights and its gradient is zero almost everywhere. CMA-ES
(Hansen & Ostermeier 2001, the ``cma`` package) needs only the ranking of sampled weight
vectors, which the mean over many start states gives in fine steps. Measured with
``benchmarks/nn_optimisers.py`` (``results/issue-9/nn_optimisers.jsonl``), 300 iterations:

* MC, a quick run's model: at the same 2,850 samples CMA-ES reached −42.6 where random
  search from its starting distribution reached −45.0; from the CMA-ES solution, steps of
  10⁻³ of the weights' scale moved the return in every one of 100 random directions, steps
  of 10⁻⁴ in 82 of them -- a staircase of fine steps, whose exact gradient is zero between them;
* CPB, the paper-scale shared model (1,000 data start states): at 5,700 samples CMA-ES
  reached −28.88, random search −29.70. From the CMA-ES solution every one of 200 directions
  moved the return already at 10⁻⁴, by a median 4·10⁻⁴, and scoring the same net alone
  instead of in a batch of 201 moved it by 10⁻⁴ (batched products round differently): the
  solution sits on failure thresholds, where a finite-difference gradient is rounding noise.

For nets with more than ``full_covariance_limit`` weights (the IB's three nets: 10,923) it
runs separable CMA-ES (Ros & Hansen 2008: a diagonal covariance, linear cost per sample) --
a full covariance of 10⁴ dimensions would cost 10⁸ numbers and cubic-time
eigendecompositions. Initial step sizes are 1/√fan-in per weight, so no layer starts saturated.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd
import torch

from gprl.baselines.networks import InputScaling, NetworkLayout, NeuralPolicy, PolicyBatch
from gprl.exceptions import NotFittedError
from gprl.progress import ProgressBar
from gprl.search.inputs import policy_inputs

logger = logging.getLogger(__name__)

__all__ = ["NeuralPolicyBaseline"]


class NeuralPolicyBaseline:
    """Train the paper's NN policy on a world model, with the equations' own fitness.

    Args:
        hidden: tanh layer sizes; None: the paper's -- (10, 10) for Markov benchmarks (MC,
            CPB), (20,) for history benchmarks (IB).
        separate_nets: one net per action (None: as the paper, for the IB's three actions
            only, i.e. when the model has a history).
        n_generations: CMA-ES iterations.
        population_size: samples per iteration (None: CMA-ES' default 4 + 3 ln n).
        sigma0: initial step size, in units of 1/√fan-in per weight.
        full_covariance_limit: above this many weights, separable (diagonal) CMA-ES.
        seed: seeds CMA-ES' sampling (the start states are the search's, see :meth:`fit`).
        progress: a progress bar over the iterations; None: when a person watches.

    Attributes (after ``fit``):
        policy_: the best net seen (a :class:`~gprl.baselines.networks.NeuralPolicy`).
        fitness_: its model fitness, the number GPRL's front is compared with.
        history_: per iteration the best and median fitness of the samples, the best so far,
            the step size and the seconds.
        start_states_, horizon_, gamma_, per_step_: what the fitness was computed on.
    """

    registry_name = "nn-policy"

    def __init__(
        self,
        *,
        hidden: tuple[int, ...] | None = None,
        separate_nets: bool | None = None,
        n_generations: int = 300,
        population_size: int | None = None,
        sigma0: float = 1.0,
        full_covariance_limit: int = 1000,
        seed: int | None = 0,
        progress: bool | None = None,
    ) -> None:
        self.hidden = hidden
        self.separate_nets = separate_nets
        self.n_generations = n_generations
        self.population_size = population_size
        self.sigma0 = sigma0
        self.full_covariance_limit = full_covariance_limit
        self.seed = seed
        self.progress = progress

    def _check_parameters(self) -> None:
        for name in ("n_generations", "full_covariance_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}.")
        if self.population_size is not None and (not isinstance(self.population_size, int) or self.population_size < 2):
            raise ValueError(f"population_size must be an int of at least 2 or None, got {self.population_size!r}.")
        if not (isinstance(self.sigma0, (int, float)) and np.isfinite(self.sigma0) and self.sigma0 > 0):
            raise ValueError(f"sigma0 must be a positive number, got {self.sigma0!r}.")

    def fit(self, model: Any, transitions: Any, search: Any) -> NeuralPolicyBaseline:
        """Train on ``model`` with the fitness a run of ``search`` (a :class:`~gprl.GPRL`) scores
        equations by: the same start states (drawn from ``search.seed``), T, γ and inputs."""
        import cma

        self._check_parameters()
        run, layout, scaling = self.problem(model, transitions, search)
        diagonal = layout.n_parameters > self.full_covariance_limit
        options = {
            "CMA_stds": (self.sigma0 / np.sqrt(layout.fan_in())).tolist(),
            "CMA_diagonal": True if diagonal else 0, "maxiter": self.n_generations,
            "verbose": -9, "verb_log": 0, "verb_disp": 0,  # no files, no printing: our own progress and history
            "seed": np.nan,  # we seed numpy's global generator ourselves, see _private_global_rng
        }
        if self.population_size is not None:
            options["popsize"] = self.population_size
        random_state = np.random.RandomState(self.seed)
        with _private_global_rng(random_state):
            strategy = cma.CMAEvolutionStrategy(np.zeros(layout.n_parameters), 1.0, options)
        logger.info("NN policy %s: %d weights, %s CMA-ES, %d samples per iteration, %d start states",
                    layout.to_dict(), layout.n_parameters, "separable" if diagonal else "full",
                    strategy.popsize, len(run.start_states))
        best_vector, best_fitness, records = None, -np.inf, []
        with ProgressBar(self.progress, total=self.n_generations, description="NN policy", unit="gen") as bar:
            for iteration in range(self.n_generations):
                started = time.perf_counter()
                with _private_global_rng(random_state):
                    samples = strategy.ask()
                vectors = torch.as_tensor(np.asarray(samples), dtype=torch.float32, device=run.fitness.device)
                fitness = run.fitness.evaluate_batch(PolicyBatch(layout, vectors, scaling), len(samples))
                with _private_global_rng(random_state):
                    strategy.tell(samples, (-fitness).tolist())
                if fitness.max() > best_fitness:
                    best_fitness, best_vector = float(fitness.max()), np.asarray(samples[int(fitness.argmax())])
                records.append({"iteration": iteration + 1, "best": float(fitness.max()),
                                "median": float(np.median(fitness)), "best_so_far": best_fitness,
                                "sigma": float(strategy.sigma), "seconds": time.perf_counter() - started})
                bar.update()
                bar.set_postfix(best=f"{best_fitness:.4g}")
                if strategy.stop() and "maxiter" not in strategy.stop():
                    logger.info("CMA-ES stopped after %d iterations: %s", iteration + 1, strategy.stop())
                    break
        self.policy_ = NeuralPolicy(
            layout, np.asarray(best_vector, dtype=np.float64), scaling, tuple(run.variables),
            np.asarray(model.action_low, dtype=np.float64), np.asarray(model.action_high, dtype=np.float64),
            run.normalization, run.history,
        )
        self.fitness_ = best_fitness
        self.history_ = pd.DataFrame.from_records(records)
        self.start_states_ = run.start_states
        self.horizon_, self.gamma_, self.per_step_ = run.horizon, run.gamma, run.per_step
        return self

    def problem(self, model: Any, transitions: Any, search: Any) -> tuple[Any, NetworkLayout, InputScaling]:
        """What :meth:`fit` optimises: the search run whose fitness scores the nets, the nets'
        layout, and their input scaling (fitted on up to 10,000 of the data's states).

        A weight vector ``w`` of ``layout.n_parameters`` scores
        ``run.fitness.evaluate_batch(PolicyBatch(layout, w[None], scaling), 1)``; other
        optimisers can be compared on exactly this problem (``benchmarks/nn_optimisers.py``).
        """
        from gprl.search.loop import SearchRun

        search._validate()
        run = SearchRun(search, model, transitions, None)
        layout = self.layout_for(len(run.variables), run.n_actions, history=run.history)
        pool = transitions.history_windows(run.history) if run.history else transitions.states
        rows = np.random.default_rng(0).choice(len(pool), size=min(10_000, len(pool)), replace=False)
        scaling = InputScaling.fitted(policy_inputs(pool[rows], run.normalization), model.action_low, model.action_high)
        return run, layout, scaling

    def model_return(self, model: Any, transitions: Any, search: Any) -> float:
        """The trained net's fitness on ``model`` (e.g. one member of an ensemble), scored as
        :meth:`fit` scores: the start states, T, γ and inputs a run of ``search`` uses."""
        from gprl.search.loop import SearchRun

        if not hasattr(self, "policy_"):
            raise NotFittedError("this NeuralPolicyBaseline is not fitted yet; call fit(model, transitions, search).")
        run = SearchRun(search, model, transitions, None)
        vectors = torch.as_tensor(self.policy_.parameters.reshape(1, -1), dtype=torch.float32, device=run.fitness.device)
        return float(run.fitness.evaluate_batch(PolicyBatch(self.policy_.layout, vectors, self.policy_.scaling), 1)[0])

    def layout_for(self, n_inputs: int, n_actions: int, *, history: int) -> NetworkLayout:
        """The nets' shape: the given ``hidden`` and ``separate_nets``, else the paper's."""
        hidden = tuple(self.hidden) if self.hidden is not None else ((20,) if history else (10, 10))
        separate = self.separate_nets if self.separate_nets is not None else bool(history)
        return NetworkLayout(n_inputs, hidden, n_actions, n_actions if separate else 1)

    def get_params(self) -> dict[str, Any]:
        return {"hidden": None if self.hidden is None else list(self.hidden), "separate_nets": self.separate_nets,
                "n_generations": self.n_generations, "population_size": self.population_size,
                "sigma0": self.sigma0, "full_covariance_limit": self.full_covariance_limit,
                "seed": self.seed, "progress": self.progress}

    def __repr__(self) -> str:
        return f"NeuralPolicyBaseline(hidden={self.hidden}, n_generations={self.n_generations}, seed={self.seed})"


@contextlib.contextmanager
def _private_global_rng(state: np.random.RandomState) -> Iterator[None]:
    """Run ``cma`` (which draws from numpy's global generator) on a private generator state,
    leaving the caller's global state as it was: same seed, same samples, whatever else runs."""
    saved = np.random.get_state()
    np.random.set_state(state.get_state())
    try:
        yield
    finally:
        state.set_state(np.random.get_state())
        np.random.set_state(saved)
