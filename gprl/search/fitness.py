"""Model-based return: roll whole populations of policies out in a world model at once.

The fitness of a policy is the mean, over a fixed set of start states, of its discounted
return ``sum_k gamma**k r_k`` over ``horizon`` steps in a world model. Every individual sees
the same start states, so fitnesses are comparable within and across generations.

Speed comes from batching everything: all individuals times all start states advance in
one world-model call per time step, and all trees are interpreted together by
:mod:`gprl.search.interpreter`. Rollouts that reach an absorbing state stop costing work: their
state is frozen, so the reward they just received repeats for the rest of the horizon and
is added in one go (``compact=True``). A fitness cache keyed by the simplified expression
skips individuals seen before.

Policies that produce NaN or infinity (in an action, or through the model's response)
get ``invalid_fitness``, a large negative but *finite* number, so that selection and
statistics keep working; they are counted in ``stats.n_nonfinite``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from gprl.gp.cache_key import SimplifiedKey
from gprl.search.cache import FitnessCache
from gprl.search.interpreter import CompiledPopulation, PrimitiveSetLike, compile_population

logger = logging.getLogger(__name__)

INVALID_FITNESS = -1.0e9
"""Fitness of a policy whose rollout produced NaN or infinity: far below any real return
(the worst CPB return is -31.75, the worst IB cost per step a few hundred) yet finite."""


@dataclass
class FitnessStats:
    """Running counters of a :class:`ModelReturn` (all calls together)."""

    n_calls: int = 0
    n_individuals: int = 0  # individuals asked for
    n_evaluations: int = 0  # distinct individuals actually rolled out
    n_cache_hits: int = 0
    n_duplicates: int = 0  # repeats within one call, evaluated once
    n_nonfinite: int = 0  # rollouts given invalid_fitness
    n_rows_stepped: int = 0  # (individual, start state) rows passed to model.step
    n_model_calls: int = 0
    seconds: float = 0.0
    seconds_keys: float = 0.0  # cache keys (simplification)
    seconds_compile: float = 0.0
    seconds_interpreter: float = 0.0
    seconds_model: float = 0.0

    @property
    def seconds_bookkeeping(self) -> float:
        """Everything else: input building, compaction, reward accumulation."""
        return self.seconds - self.seconds_keys - self.seconds_compile - self.seconds_interpreter - self.seconds_model

    def as_dict(self) -> dict[str, float]:
        """Counters as a flat dict (for logs and JSON lines)."""
        return {**asdict(self), "seconds_bookkeeping": self.seconds_bookkeeping}


class _PolicyInputs:
    """The primitive set seen through the world model's input names (column order)."""

    def __init__(self, primitive_set: PrimitiveSetLike, input_names: Sequence[str]) -> None:
        self.variable_names = tuple(input_names)
        self.primitives = primitive_set.primitives


def _as_tree_list(individual: Any) -> list[Any]:
    """An individual is a list of trees; a bare tree (a list of nodes) is a 1-action policy."""
    if len(individual) and hasattr(individual[0], "arity"):
        return [individual]
    return list(individual)


class ModelReturn:
    """Fitness function: mean discounted model return of each individual.

    Args:
        model: a ``WorldModel``; its ``device`` hosts the rollouts.
        start_states: ``(n_start_states, n_states)``, or ``(n, history, n_states)`` windows
            for a history model (see :func:`gprl.data.sample_start_states`).
        primitive_set: supplies ``primitives[name].torch`` for every node name.
        horizon: the paper's T.
        gamma: discount; give it or ``quality``, not both.
        quality: sets ``gamma = quality ** (1 / (horizon - 1))``, the weight left on the last step.
        per_step: divide the return by ``horizon`` (the IB reports mean cost per step).
        normalization: ``(mean, std)`` per model state variable; policy inputs are then
            ``(x - mean) / std`` (the world model's training statistics).
        input_names: policy variable names in column order; each is a model state name
            (lag 0) or ``"<state>_<lag>"`` for history models. Defaults to
            ``primitive_set.variable_names``.
        chunk_rows: most rows per ``model.step`` call (bounds memory).
        max_rollout_rows: individuals are rolled out in groups of at most this many
            (individual, start state) rows.
        compact: stop stepping a rollout once the model calls it terminal; its last reward
            repeats to the horizon. This is also what makes terminal states absorbing for
            models that do not freeze them (``MLPWorldModel``). ``False`` steps every row
            for the whole horizon and takes the model's rewards as they come: a reference
            for models that freeze terminal states themselves.
        skip_absorbed_starts: score start states that are already absorbing (e.g. CPB
            data states that have failed) as ``reward(state)`` on every step, without
            rolling them out: they cost nothing and cannot be steered back by a model
            error. Needs the model's task layer, an object with ``terminal(states)`` and
            ``reward(states)`` found as ``model.physics_`` or ``model.physics``; Markov
            models only. Without one every start state is rolled out.
        cache: ``True`` for a fresh :class:`FitnessCache`, a cache to share, or ``False``.
        cache_key: maps an individual's list of trees to its cache key (default
            :class:`~gprl.gp.cache_key.SimplifiedKey`: the simplified expression, so ``add(x, 0)`` and
            ``x`` share an entry).
        invalid_fitness: fitness of a policy whose rollout produced NaN or infinity.
        dtype: float32 (fast) or float64.
    """

    def __init__(
        self,
        model: Any,
        start_states: np.ndarray | torch.Tensor,
        *,
        primitive_set: PrimitiveSetLike,
        horizon: int,
        gamma: float | None = None,
        quality: float | None = None,
        per_step: bool = False,
        normalization: tuple[Sequence[float], Sequence[float]] | None = None,
        input_names: Sequence[str] | None = None,
        chunk_rows: int = 2**20,
        max_rollout_rows: int = 2**20,
        compact: bool = True,
        skip_absorbed_starts: bool = True,
        cache: FitnessCache | bool = True,
        cache_key: Callable[[Sequence[Any]], Hashable] | None = None,
        invalid_fitness: float = INVALID_FITNESS,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}.")
        self.model = model
        self.horizon = horizon
        self.gamma = _discount(gamma, quality, horizon)
        self.per_step = per_step
        self.chunk_rows = _positive_int("chunk_rows", chunk_rows)
        self.max_rollout_rows = _positive_int("max_rollout_rows", max_rollout_rows)
        self.compact = compact
        self.invalid_fitness = float(invalid_fitness)
        self.dtype = dtype
        self.device = torch.device(getattr(model, "device", "cpu"))
        self.history = int(getattr(model, "history", 0) or 0)
        self.state_names = tuple(model.state_names)
        self.n_actions = len(model.action_names)
        self.cache = FitnessCache() if cache is True else (cache or None)
        self.cache_key = cache_key or SimplifiedKey(primitive_set)
        self.stats = FitnessStats()

        self.start_states = self._check_start_states(start_states)
        self._split_absorbed_starts(skip_absorbed_starts)
        names = tuple(primitive_set.variable_names) if input_names is None else tuple(input_names)
        self._policy_inputs = _PolicyInputs(primitive_set, names)
        self._input_columns = self._columns_of(names)
        self._normalization = self._check_normalization(normalization)
        self._inputs_are_states = self._normalization is None and self._input_columns.tolist() == list(
            range(len(self.state_names) * max(self.history, 1))
        )
        self._action_low = torch.as_tensor(model.action_low, dtype=dtype, device=self.device)
        self._action_high = torch.as_tensor(model.action_high, dtype=dtype, device=self.device)
        discounts = self.gamma ** np.arange(horizon, dtype=np.float64)
        self._discounts = discounts.tolist()
        # tail[t]: discount mass of the steps after t, earned by a frozen rollout's repeated reward.
        self._tails = (np.cumsum(discounts[::-1])[::-1] - discounts).tolist()

    # ----------------------------------------------------------------- validation
    def _check_start_states(self, start_states: np.ndarray | torch.Tensor) -> torch.Tensor:
        states = torch.as_tensor(np.asarray(start_states, dtype=np.float64)) if not isinstance(
            start_states, torch.Tensor
        ) else start_states.detach()
        n_states = len(self.state_names)
        expected = (n_states,) if self.history == 0 else (self.history, n_states)
        if states.dim() != 1 + len(expected) or tuple(states.shape[1:]) != expected or len(states) == 0:
            raise ValueError(
                f"start_states must have shape (n_start_states, {', '.join(map(str, expected))}) for this "
                f"{'history' if self.history else 'Markov'} model, got {tuple(states.shape)}; "
                "build them with gprl.data.sample_start_states(...)."
            )
        if not torch.isfinite(states).all():
            raise ValueError("start_states contain NaN or infinity; drop those rows.")
        # A copy: the caller's array must not change, whatever the rollouts do.
        return states.to(device=self.device, dtype=self.dtype, copy=True).contiguous()

    def _split_absorbed_starts(self, enabled: bool) -> None:
        """Set ``live_start_states`` and the constant return of the absorbed ones."""
        task = _task_layer(self.model) if enabled and self.history == 0 else None
        absorbed = np.zeros(len(self.start_states), dtype=bool)
        self._absorbed_return = 0.0  # summed over the absorbed start states
        if task is not None:
            states = self.start_states.to(torch.float64).cpu().numpy()
            absorbed = np.asarray(task.terminal(states), dtype=bool).reshape(-1)
            rewards = np.asarray(task.reward(states), dtype=np.float64).reshape(-1)[absorbed]
            discount_sum = float(np.sum(self.gamma ** np.arange(self.horizon, dtype=np.float64)))
            self._absorbed_return = float(rewards.sum()) * discount_sum
        self.n_absorbed_starts = int(absorbed.sum())
        self.live_start_states = self.start_states[torch.as_tensor(~absorbed, device=self.device)]

    def _columns_of(self, names: Sequence[str]) -> torch.Tensor:
        """Flat index into a state (``var``) or window (``lag * n_states + var``) per input name."""
        n_states = len(self.state_names)
        lags = max(self.history, 1)
        columns = []
        for name in names:
            if name in self.state_names:
                columns.append(self.state_names.index(name))
                continue
            base, _, lag = name.rpartition("_")
            if base in self.state_names and lag.isdigit() and int(lag) < lags:
                columns.append(int(lag) * n_states + self.state_names.index(base))
                continue
            raise ValueError(
                f"policy input {name!r} is not a model state ({', '.join(self.state_names)})"
                + (f" nor '<state>_<lag>' with lag < {lags}" if self.history else "")
                + "; rename the primitive set's variables or pass input_names."
            )
        return torch.as_tensor(columns, dtype=torch.long, device=self.device)

    def _check_normalization(self, normalization: Any) -> tuple[torch.Tensor, torch.Tensor] | None:
        if normalization is None:
            return None
        try:
            mean, std = (np.asarray(part, dtype=np.float64).reshape(-1) for part in normalization)
        except (TypeError, ValueError):
            raise ValueError(
                f"normalization must be a (mean, std) pair of arrays, got {type(normalization).__name__}."
            ) from None
        n_states = len(self.state_names)
        if mean.shape != (n_states,) or std.shape != (n_states,) or not (std > 0).all():
            raise ValueError(
                f"normalization needs one mean and one positive std per state variable ({n_states}), "
                f"got mean shape {mean.shape} and std {std.tolist()}."
            )
        variables = (self._input_columns % n_states).cpu().numpy()
        return (
            torch.as_tensor(mean[variables], dtype=self.dtype, device=self.device),
            torch.as_tensor(std[variables], dtype=self.dtype, device=self.device),
        )

    # ----------------------------------------------------------------- public API
    @property
    def n_nonfinite(self) -> int:
        """How many rollouts produced NaN or infinity and scored ``invalid_fitness``."""
        return self.stats.n_nonfinite

    def __call__(self, individuals: Sequence[Any]) -> np.ndarray:
        """Return the fitness of every individual (a list of trees, one per action)."""
        started = time.perf_counter()
        policies = [self._check_individual(individual, position) for position, individual in enumerate(individuals)]
        keys_started = time.perf_counter()
        keys = [self.cache_key(trees) for trees in policies]
        self.stats.seconds_keys += time.perf_counter() - keys_started

        fitness = np.empty(len(policies), dtype=np.float64)
        pending: dict[Hashable, list[int]] = {}
        for position, key in enumerate(keys):
            if key in pending:
                pending[key].append(position)
                self.stats.n_duplicates += 1
                continue
            cached = self.cache.get(key) if self.cache is not None else None
            if cached is not None:
                fitness[position] = cached
                self.stats.n_cache_hits += 1
            else:
                pending[key] = [position]
        if pending:
            unique = [policies[positions[0]] for positions in pending.values()]
            values = self._evaluate(unique)
            for (key, positions), value in zip(pending.items(), values):
                fitness[positions] = value
                if self.cache is not None:
                    self.cache.put(key, float(value))
        self.stats.n_calls += 1
        self.stats.n_individuals += len(policies)
        self.stats.seconds += time.perf_counter() - started
        logger.debug(
            "model return of %d individuals: %d rolled out, %.2f s", len(policies), len(pending),
            time.perf_counter() - started,
        )
        return fitness

    def _check_individual(self, individual: Any, position: int) -> list[Any]:
        trees = _as_tree_list(individual)
        if len(trees) != self.n_actions:
            raise ValueError(
                f"individual {position} has {len(trees)} trees but the model has {self.n_actions} "
                f"actions ({', '.join(self.model.action_names)}); give one tree per action."
            )
        return trees

    def _evaluate(self, policies: list[list[Any]]) -> np.ndarray:
        """Roll out distinct policies, in groups that fit ``max_rollout_rows``."""
        n_live = len(self.live_start_states)
        if n_live == 0:  # every start state is absorbing: nothing a policy does matters
            self.stats.n_evaluations += len(policies)
            return np.full(len(policies), self._mean_return(np.zeros(len(policies))))
        group = max(1, self.max_rollout_rows // n_live)
        returns = [self._rollout(policies[start : start + group]) for start in range(0, len(policies), group)]
        return np.concatenate(returns)

    def _mean_return(self, live_sums: np.ndarray) -> np.ndarray:
        """Fitness from the summed returns of the live start states of each policy."""
        mean = (live_sums + self._absorbed_return) / len(self.start_states)
        return mean / self.horizon if self.per_step else mean

    # ----------------------------------------------------------------- rollout
    def _compile(self, policies: list[list[Any]]) -> CompiledPopulation:
        started = time.perf_counter()
        trees = [tree for trees in policies for tree in trees]
        population = compile_population(
            trees,
            self._policy_inputs,
            input_index=np.repeat(np.arange(len(policies)), self.n_actions),
            dtype=self.dtype,
            device=self.device,
        )
        self.stats.seconds_compile += time.perf_counter() - started
        return population

    def _inputs(self, states: torch.Tensor) -> torch.Tensor:
        """Policy inputs ``(individuals, rows, n_inputs)`` from states or windows."""
        flat = states.reshape(states.shape[0], states.shape[1], -1)
        if self._inputs_are_states:
            return flat
        inputs = flat.index_select(2, self._input_columns)
        if self._normalization is not None:
            mean, std = self._normalization
            inputs = (inputs - mean) / std
        return inputs

    def _step(self, states: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``model.step`` in chunks of ``chunk_rows``; rewards ``(n,)``, terminals bool ``(n,)``."""
        started = time.perf_counter()
        parts = []
        for start in range(0, len(states), self.chunk_rows):
            result = self.model.step(states[start : start + self.chunk_rows], actions[start : start + self.chunk_rows])
            parts.append(result)
            self.stats.n_model_calls += 1
        if len(parts) == 1:
            next_states, rewards, terminals = parts[0]
        else:
            next_states = torch.cat([part[0] for part in parts])
            rewards = torch.cat([part[1].reshape(-1) for part in parts])
            terminals = torch.cat([part[2].reshape(-1) for part in parts])
        self.stats.seconds_model += time.perf_counter() - started
        self.stats.n_rows_stepped += len(states)
        return (
            next_states.to(self.dtype).reshape(states.shape),
            rewards.reshape(-1).to(torch.float64),
            terminals.reshape(-1).to(torch.bool),
        )

    @torch.no_grad()  # not inference_mode: tensors a model allocates here must stay usable outside
    def _rollout(self, policies: list[list[Any]]) -> np.ndarray:
        """Fitness of each policy; the whole group advances together.

        The live rollouts form a dense block (policies x start states) that shrinks as
        start states and policies finish; inside it only rows not yet absorbed are stepped.
        """
        n_policies, n_start = len(policies), len(self.live_start_states)
        block = _Block.start(self.live_start_states, n_policies)
        population = self._compile(policies)
        rollout = _RolloutState(
            returns=torch.zeros(n_policies * n_start, dtype=torch.float64, device=self.device),
            invalid=torch.zeros(n_policies, dtype=torch.bool, device=self.device),
            done=None if self.compact else torch.zeros(n_policies * n_start, dtype=torch.bool, device=self.device),
        )
        for step in range(self.horizon):
            self._advance(block, population, step, rollout)
            if not block.compact(n_start):
                break
            if block.kept_policies is not None:  # cheap: no tree is parsed again
                started = time.perf_counter()
                population = population.subset(block.kept_policies.cpu().numpy())
                self.stats.seconds_compile += time.perf_counter() - started

        fitness = self._mean_return(rollout.returns.view(n_policies, n_start).sum(1).cpu().numpy())
        bad_policies = rollout.invalid.cpu().numpy() | ~np.isfinite(fitness)
        fitness[bad_policies] = self.invalid_fitness
        self.stats.n_nonfinite += int(bad_policies.sum())
        self.stats.n_evaluations += n_policies
        return fitness

    def _advance(self, block: _Block, population: CompiledPopulation, step: int, rollout: _RolloutState) -> None:
        """One time step of every live row of ``block``: act, step the model, book rewards."""
        n_block, n_columns = block.active.shape
        state_shape = tuple(block.states.shape[2:])
        started = time.perf_counter()
        raw = population.evaluate(self._inputs(block.states))  # (n_block * n_actions, n_columns)
        self.stats.seconds_interpreter += time.perf_counter() - started
        actions = raw.view(n_block, self.n_actions, n_columns).transpose(1, 2).reshape(-1, self.n_actions)
        flat_states = block.states.view(n_block * n_columns, *state_shape)

        every_row = block.n_active == n_block * n_columns  # then no gather and no scatter
        rows = None if every_row else block.active.view(-1).nonzero().squeeze(1)
        global_rows = block.global_rows.view(-1) if every_row else block.global_rows.view(-1)[rows]
        row_states = flat_states if every_row else flat_states.index_select(0, rows)
        row_actions = actions if every_row else actions.index_select(0, rows)
        bad = None
        if not bool(torch.isfinite(row_actions.sum())):  # one reduction; per row only when needed
            finite = torch.isfinite(row_actions).all(1)
            bad = ~finite if rollout.done is None else ~finite & ~rollout.done[global_rows]
            row_actions = torch.where(finite.unsqueeze(1), row_actions, torch.zeros_like(row_actions))
        row_actions = torch.clamp(row_actions, self._action_low, self._action_high)

        next_states, rewards, terminals = self._step(row_states, row_actions)
        if not bool(torch.isfinite(rewards.sum() + next_states.sum())):
            finite = torch.isfinite(next_states.reshape(len(rewards), -1)).all(1) & torch.isfinite(rewards)
            bad = ~finite if bad is None else bad | ~finite
            rewards = torch.where(finite, rewards, torch.zeros_like(rewards))
            next_states = torch.where(finite.view(-1, *[1] * len(state_shape)), next_states, 0.0)
        rollout.returns.index_add_(0, global_rows, rewards * self._discounts[step])
        if every_row:  # a copy, in case the model hands out a buffer it reuses
            flat_states.copy_(next_states)
        else:
            flat_states.index_copy_(0, rows, next_states)

        if rollout.done is not None:
            rollout.done[global_rows[terminals]] = True
        elif bool(terminals.any()):  # frozen from now on: the reward repeats to the horizon
            rollout.returns.index_add_(0, global_rows[terminals], rewards[terminals] * self._tails[step])
            finished = terminals.nonzero().squeeze(1) if every_row else rows[terminals]
            block.active.view(-1)[finished] = False
        if bad is not None and bool(bad.any()):
            bad_rows = bad.nonzero().squeeze(1) if every_row else rows[bad]
            rollout.invalid[block.policy_ids[bad_rows // n_columns]] = True
            block.active &= ~rollout.invalid[block.policy_ids].unsqueeze(1)


@dataclass
class _RolloutState:
    """Per-group results: returns per (policy, start state) row, invalid policies, and the
    terminal flags of rows that are stepped on regardless (``compact=False`` only)."""

    returns: torch.Tensor
    invalid: torch.Tensor
    done: torch.Tensor | None


class _Block:
    """The live part of a rollout group: policies x start states still being stepped."""

    def __init__(self, states: torch.Tensor, policy_ids: torch.Tensor, start_ids: torch.Tensor) -> None:
        self.states = states  # (n_block, n_columns, *state_shape)
        self.policy_ids = policy_ids  # block row -> policy
        self.start_ids = start_ids  # block column -> start state
        self.active = torch.ones(len(policy_ids), len(start_ids), dtype=torch.bool, device=states.device)
        self.n_active = self.active.numel()
        self.kept_policies: torch.Tensor | None = None
        self.global_rows = self._global_rows(len(start_ids))

    @classmethod
    def start(cls, start_states: torch.Tensor, n_policies: int) -> _Block:
        device = start_states.device
        states = start_states.unsqueeze(0).repeat(n_policies, *[1] * start_states.dim())
        return cls(states, torch.arange(n_policies, device=device), torch.arange(len(start_states), device=device))

    def _global_rows(self, n_start: int) -> torch.Tensor:
        """Row of each block entry in the (policies * start states) result arrays."""
        return self.policy_ids.unsqueeze(1) * n_start + self.start_ids.unsqueeze(0)

    def compact(self, n_start: int) -> bool:
        """Drop finished start states and, in batches, finished policies; ``False`` when all done.

        Dropping policies means rebuilding the interpreter's index tensors, so it waits
        until a quarter of the block's policies are finished; ``kept_policies`` then says
        which of the old block's policies remain.
        """
        self.kept_policies = None
        columns_alive = self.active.any(0)
        n_columns = int(columns_alive.sum())
        if n_columns == 0:
            return False
        changed = False
        if n_columns < len(self.start_ids):
            self.active, self.states = self.active[:, columns_alive], self.states[:, columns_alive]
            self.start_ids = self.start_ids[columns_alive]
            changed = True
        policies_alive = self.active.any(1)
        if int(policies_alive.sum()) <= 0.75 * len(self.policy_ids):
            self.active, self.states = self.active[policies_alive], self.states[policies_alive]
            self.policy_ids = self.policy_ids[policies_alive]
            self.kept_policies = policies_alive.nonzero().squeeze(1)  # positions in the old block
            changed = True
        if changed:
            self.states = self.states.contiguous()
            self.global_rows = self._global_rows(n_start)
        self.n_active = int(self.active.sum())
        return True


def _task_layer(model: Any) -> Any:
    """The model's reward/terminal functions of a state, if it exposes them."""
    for attribute in ("physics_", "physics"):
        task = getattr(model, attribute, None)
        if callable(getattr(task, "terminal", None)) and callable(getattr(task, "reward", None)):
            return task
    return None


def _positive_int(name: str, value: Any) -> int:
    if not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}.")
    return value


def _discount(gamma: float | None, quality: float | None, horizon: int) -> float:
    """``gamma`` itself, or the gamma that leaves weight ``quality`` on the last step."""
    if (gamma is None) == (quality is None):
        raise ValueError(
            f"give exactly one of gamma and quality, got gamma={gamma!r} and quality={quality!r}."
        )
    if quality is not None:
        if not 0 < quality <= 1:
            raise ValueError(f"quality must lie in (0, 1], got {quality!r}.")
        return float(quality ** (1.0 / (horizon - 1))) if horizon > 1 else 1.0
    if not 0 < gamma <= 1:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma!r}.")
    return float(gamma)
