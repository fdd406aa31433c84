"""Batched rollouts: a group of policies advances from every start state at once.

All individuals times all start states advance in one world-model call per time step,
and all trees are interpreted together by :mod:`gprl.search.interpreter`: a generation at
paper scale is 1000 policies x 1000 start states x 100 steps, 10^8 rows, so any Python work
per policy or per state would dominate.

Rollouts that reach an absorbing state stop costing work (``compact=True``): their state
is frozen, so the reward they just received repeats for the rest of the horizon and is
added in one go. The live rollouts form a dense block (policies x start states) that
shrinks as start states and policies finish; inside it only rows not yet absorbed are
stepped. NaN or infinity in an action or in the model's response marks the policy
invalid and stops its rows; :class:`~gprl.search.fitness.ModelReturn` turns the returns
into fitness. On the CPU in float32, with compiled tree programs, the live rows are stored
policy by policy instead of as a masked block (:mod:`gprl.search.segment_rollout`): the same
numbers, without work on finished rows.

A policy given a fitness it must beat (a local-search copy must beat its original) stops
as soon as it provably cannot: when no step rewards more than ``max_reward``, the return
booked so far plus ``max_reward`` on every remaining live step bounds the final return from
above, and floating-point addition and division are monotone, so a bound at or below the
target proves the final fitness is too. Such a policy is *pruned*: its rows stop and its
return is not reported. Every other policy's return is computed exactly as without pruning.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from gprl.search import step_kernels
from gprl.search.inputs import InputColumns
from gprl.search.interpreter import CompiledPopulation, compile_population
from gprl.search.program_compiler import ShapeMemo
from gprl.search.segment_rollout import run_segments, supports_segments
from gprl.threads import rollout_threads

if TYPE_CHECKING:
    from gprl.search.fitness import FitnessStats


class PopulationRollout:
    """Discounted returns of groups of policies from fixed start states in a world model.

    Args:
        model: a ``WorldModel`` with ``step``, ``action_names`` and action bounds.
        start_states: ``(n, n_states)`` or ``(n, history, n_states)`` on ``device``, in
            ``dtype``; the states every policy starts from (absorbed ones already dropped).
        inputs: what a policy reads from a state; also the primitive set the trees compile against.
        horizon, gamma: rollout length and discount.
        chunk_rows: most rows per ``model.step`` call (bounds memory).
        compact: freeze terminal rollouts and repeat their last reward (see the module
            docstring); ``False`` steps every row for the whole horizon.
        max_reward: no step of the model rewards more (the task's bound); None: unknown, no
            policy is ever pruned.
        stats: counters this object adds its model calls, rows and timings to.
    """

    def __init__(
        self,
        model: Any,
        start_states: torch.Tensor,
        inputs: InputColumns,
        *,
        horizon: int,
        gamma: float,
        chunk_rows: int,
        compact: bool,
        dtype: torch.dtype,
        device: torch.device,
        stats: FitnessStats,
        max_reward: float | None = None,
    ) -> None:
        self.model = model
        self.start_states = start_states
        self.inputs = inputs
        self.horizon = horizon
        self.chunk_rows = chunk_rows
        self.compact = compact
        self.dtype = dtype
        self.device = device
        self.stats = stats
        self.max_reward = max_reward
        self.n_actions = len(model.action_names)
        self._shapes = ShapeMemo()  # local-search copies have the shapes of earlier generations' best
        self._action_low = torch.as_tensor(model.action_low, dtype=dtype, device=device)
        self._action_high = torch.as_tensor(model.action_high, dtype=dtype, device=device)
        # One pass per side of the model call instead of torch's ~20 (CPU, float32, compact only).
        self._compiled_bookkeeping = (compact and device.type == "cpu" and dtype == torch.float32
                                      and step_kernels.available())
        self._action_bounds = (self._action_low.cpu().numpy(), self._action_high.cpu().numpy())
        #: store live rows policy by policy (:mod:`gprl.search.segment_rollout`) where the
        #: policies can act on segments; False keeps the dense block (same results).
        self.segments = True
        #: step one row per group of twin rows (same state, same action) in segment rollouts
        #: (:mod:`gprl.search.twin_rows`); False steps every row (same results).
        self.twins = True
        discounts = gamma ** np.arange(horizon, dtype=np.float64)
        self._discounts = discounts.tolist()
        # tail[t]: discount mass of the steps after t, earned by a frozen rollout's repeated reward.
        self._tails = (np.cumsum(discounts[::-1])[::-1] - discounts).tolist()

    @torch.no_grad()  # not inference_mode: tensors a model allocates here must stay usable outside
    def run(self, policies: list[list[Any]], pruning: Pruning | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll out every policy (a list of trees, one per action); the whole group advances together.

        Args:
            pruning: fitness each policy must beat, and how summed returns become fitness;
                a policy that provably cannot beat its target is stopped (needs ``max_reward``).

        Returns:
            The discounted returns of each policy summed over the start states (float64),
            whether each policy produced NaN or infinity (bool), and whether it was pruned
            (bool; its return is then only a partial sum).
        """
        return self.run_compiled(self._compile(policies), len(policies), pruning)

    @torch.no_grad()
    def run_compiled(self, population: ActionSource, n_policies: int,
                     pruning: Pruning | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`run` for policies already in batch form: anything that maps the inputs of
        ``n_policies`` slabs to their actions like a compiled population (see
        :class:`ActionSource`), e.g. a batch of neural-network policies."""
        with rollout_threads():
            return self._run(population, n_policies, pruning)

    def _run(self, population: ActionSource, n_policies: int,
             pruning: Pruning | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n_start = len(self.start_states)
        prune = pruning is not None and self.max_reward is not None and self.compact and bool(
            np.isfinite(pruning.must_beat).any())
        if self._compiled_bookkeeping and self.segments and supports_segments(population):
            returns, invalid, pruned = run_segments(self, population, n_policies, pruning, prune)
            return returns.view(n_policies, n_start).sum(1).numpy(), invalid.numpy(), pruned.numpy()
        block = _Block.start(self.start_states, n_policies)
        rollout = _RolloutState(
            returns=torch.zeros(n_policies * n_start, dtype=torch.float64, device=self.device),
            invalid=torch.zeros(n_policies, dtype=torch.bool, device=self.device),
            done=None if self.compact else torch.zeros(n_policies * n_start, dtype=torch.bool, device=self.device),
        )
        pruned = torch.zeros(n_policies, dtype=torch.bool, device=self.device)
        for step in range(self.horizon):
            self._advance(block, population, step, rollout)
            if prune and step + 1 < self.horizon:
                self._prune(block, rollout, pruned, pruning, step, n_start)
            if not block.compact(n_start):
                break
            if block.kept_policies is not None:  # cheap: no tree is parsed again
                started = time.perf_counter()
                population = population.subset(block.kept_policies.cpu().numpy())
                self.stats.seconds_compile += time.perf_counter() - started
        sums = rollout.returns.view(n_policies, n_start).sum(1).cpu().numpy()
        return sums, rollout.invalid.cpu().numpy(), pruned.cpu().numpy()

    def _prune(self, block: _Block, rollout: _RolloutState, pruned: torch.Tensor, pruning: Pruning,
               step: int, n_start: int) -> None:
        """Stop the policies whose best possible final fitness is at most what they must beat."""
        live = torch.zeros(len(pruned), dtype=torch.float64, device=self.device)
        if self.max_reward != 0:
            live.index_add_(0, block.policy_ids, block.active.sum(1).to(torch.float64))
        if self._mark_hopeless(rollout.returns, live, pruned, rollout.invalid, pruning, step):
            block.active &= ~pruned[block.policy_ids].unsqueeze(1)

    def _mark_hopeless(self, returns: torch.Tensor, live: torch.Tensor, pruned: torch.Tensor, invalid: torch.Tensor,
                       pruning: Pruning, step: int) -> bool:
        """Mark (in ``pruned``) the policies that provably cannot beat their target; whether any new.

        Args:
            returns: per (policy, start state) row, booked so far; live: live rows per policy.
        """
        n_policies = len(pruned)
        bound = returns.view(n_policies, -1).sum(1)
        if self.max_reward != 0:  # every live row may still earn max_reward on each later step
            bound = bound + live * (self.max_reward * self._tails[step])
        hopeless = torch.as_tensor(pruning.fitness_of(bound.cpu().numpy()) <= pruning.must_beat, device=self.device)
        hopeless &= ~pruned & ~invalid
        if not bool(hopeless.any()):
            return False
        pruned |= hopeless
        self.stats.n_pruned += int(hopeless.sum())
        return True

    def _compile(self, policies: list[list[Any]]) -> CompiledPopulation:
        started = time.perf_counter()
        trees = [tree for trees in policies for tree in trees]
        population = compile_population(
            trees,
            self.inputs,
            input_index=np.repeat(np.arange(len(policies)), self.n_actions),
            dtype=self.dtype,
            device=self.device,
            shapes=self._shapes,
        )
        self.stats.seconds_compile += time.perf_counter() - started
        return population

    def _step(self, states: torch.Tensor, actions: torch.Tensor,
              step: Callable[..., Any] | None = None,
              out: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``model.step`` (or ``step``, e.g. ``model.step_newest``) in chunks of ``chunk_rows``;
        rewards ``(n,)``, terminals bool ``(n,)``. ``out``: rows for ``step`` to write the next
        states into (it takes an ``out`` argument), chunk by chunk."""
        started = time.perf_counter()
        step = self.model.step if step is None else step
        parts = []
        for start in range(0, len(states), self.chunk_rows):
            chunk = slice(start, start + self.chunk_rows)
            if out is None:
                result = step(states[chunk], actions[chunk])
            else:
                result = step(states[chunk], actions[chunk], out=out[chunk])
            parts.append(result)
            self.stats.n_model_calls += 1
        if len(parts) == 1:
            next_states, rewards, terminals = parts[0]
        else:
            next_states = out[: len(states)] if out is not None else torch.cat([part[0] for part in parts])
            rewards = torch.cat([part[1].reshape(-1) for part in parts])
            terminals = torch.cat([part[2].reshape(-1) for part in parts])
        self.stats.seconds_model += time.perf_counter() - started
        self.stats.n_rows_stepped += len(states)
        return (
            next_states.to(self.dtype).reshape(states.shape),
            rewards.reshape(-1).to(torch.float64),
            terminals.reshape(-1).to(torch.bool),
        )

    def _advance(self, block: _Block, population: ActionSource, step: int, rollout: _RolloutState) -> None:
        """One time step of every live row of ``block``: act, step the model, book rewards."""
        n_block, n_columns = block.active.shape
        state_shape = tuple(block.states.shape[2:])
        started = time.perf_counter()
        raw = population.evaluate(self.inputs(block.states))  # (n_block * n_actions, n_columns)
        self.stats.seconds_interpreter += time.perf_counter() - started
        actions = raw.view(n_block, self.n_actions, n_columns).transpose(1, 2).reshape(-1, self.n_actions)
        flat_states = block.states.view(n_block * n_columns, *state_shape)
        if self._compiled_bookkeeping:
            self._advance_compiled(block, actions, flat_states, step, rollout)
            return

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

    def _advance_compiled(self, block: _Block, actions: torch.Tensor, flat_states: torch.Tensor, step: int,
                          rollout: _RolloutState) -> None:
        """``_advance`` after the interpreter, with :mod:`gprl.search.step_kernels` (same results)."""
        state_shape = tuple(flat_states.shape[1:])
        states = flat_states.view(len(flat_states), -1).numpy()
        active = block.active.view(-1).numpy()
        rows, row_states, row_actions, bad = step_kernels.gather_live_rows(
            active, states, actions.contiguous().numpy(), self._action_bounds[0], self._action_bounds[1])
        next_states, rewards, terminals = self._step(torch.from_numpy(row_states).view(len(rows), *state_shape),
                                                     torch.from_numpy(row_actions))
        step_kernels.book_step(
            rows, next_states.reshape(len(rows), -1).contiguous().numpy(), rewards.numpy(),
            terminals.contiguous().numpy(), bad, states, active, block.global_rows.view(-1).numpy(),
            block.policy_ids.numpy(), rollout.returns.numpy(), rollout.invalid.numpy(),
            self._discounts[step], self._tails[step],
        )


class ActionSource(Protocol):
    """What a rollout asks of its policies: a :class:`CompiledPopulation` or any batch like it.

    ``evaluate(inputs)`` maps inputs ``(n_policies, n_rows, n_inputs)`` (policy ``p`` reads
    slab ``p``) to actions ``(n_policies * n_actions, n_rows)``, policy-major;
    ``subset(kept)`` is the batch of the policies at positions ``kept`` only.
    """

    def evaluate(self, inputs: torch.Tensor) -> torch.Tensor: ...

    def subset(self, groups: np.ndarray) -> ActionSource: ...


@dataclass(frozen=True)
class Pruning:
    """What each policy of a group must beat, and how its summed returns become fitness.

    Attributes:
        must_beat: ``(n_policies,)`` fitness; ``-inf`` where a policy is never pruned.
        fitness_of: summed returns over the start states -> fitness (monotone increasing).
    """

    must_beat: np.ndarray
    fitness_of: Callable[[np.ndarray], np.ndarray]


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
        if self.active.device.type == "cpu" and step_kernels.available():  # one pass instead of two reductions
            columns, policies = step_kernels.live_columns_and_policies(self.active.numpy())
            columns_alive, policies_alive = torch.from_numpy(columns), torch.from_numpy(policies)
        else:
            columns_alive, policies_alive = self.active.any(0), self.active.any(1)
        n_columns = int(columns_alive.sum())
        if n_columns == 0:
            return False
        changed = False
        if n_columns < len(self.start_ids):
            self.active, self.states = self.active[:, columns_alive], self.states[:, columns_alive]
            self.start_ids = self.start_ids[columns_alive]
            changed = True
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
