"""A compiled CPU step for the rolling IB model: a block of rows through the whole step in cache.

Through torch, :meth:`RollingWorldModel.step <gprl.models.rolling.RollingWorldModel.step>`
is some forty small operations per chunk (index selects, concatenations, two heads, two
one-step GRUs), each reading and writing its own chunk-sized tensor, plus the copy of the
shifted window; per-op overhead and memory traffic, not arithmetic, set its pace. Here
numba compiles one loop nest that takes a block of rows through everything the step does
(action clipping and application, both heads, the new observation, both GRU cells, the
window shift, the reward) while the block's intermediates stay in cache: each state row is
read once and each next-state row written once. On the 2-core development machine (AVX2,
10^6 rows, 2 threads) the step took 0.22 s this way against 0.91 s through torch, measured
alternately in one run (``benchmarks/rolling_model_speed.py``): 27 GFLOP/s of the model's
own arithmetic, which takes most of that time (copying the states alone takes 0.05 s).

The layout follows :mod:`gprl.models.compiled_kernel`: scratch is feature-major, the loops
over a block's rows are innermost so that LLVM vectorises them, layer sizes are compile-time
constants so that the loops over a unit's inputs unroll, and blocks are spread over threads
with ``prange``. Each row is computed in a fixed order, so results do not depend on the
number of threads.

Exactness. The steerings v, g, h and the reward are rounded operation by operation as torch
rounds them (see ``rounded_product``), so they are the torch path's bit for bit. The nets'
sums run in another order than torch's and the gates' sigmoid and tanh come from
:func:`_exp` (numba has no vectorised ``exp`` without Intel's SVML), so f, c and the hidden
states agree with torch to float32 rounding, not bit for bit. NaN and inf propagate as in
torch: no clamp or ReLU here turns a NaN into a number.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from gprl.envs.industrial_benchmark import IB_OBSERVATION_NAMES, apply_action_to_observation, ib_reward
from gprl.threads import configure_numba_layer, kernel_threads

if TYPE_CHECKING:
    from gprl.models.rolling import RollingWorldModel

ROWS_PER_BLOCK = 128  # scratch ~48 KiB with 16 hidden units; 32 to 256 rows timed alike (2-core AVX2 machine)
TASKS = 64  # groups of blocks handed to the threads; each allocates its scratch once
N_OBSERVATIONS = len(IB_OBSERVATION_NAMES)
N_CONTEXT = 6  # a head's context: the 3 actions and the 3 normalised steerings after them
# Value-safe fast-math only (as in compiled_kernel): fused multiply-adds and reciprocal
# multiplication, no "nnan"/"ninf" (NaN must propagate) and no "reassoc" (fixed sum order).
_FAST_MATH = {"contract", "nsz", "arcp"}


class CompiledRollingStep:
    """A fitted rolling model's step as one compiled kernel; holds float32 copies of its weights.

    Build it again after the nets change (``RollingWorldModel`` does, after ``fit`` and ``load``).
    """

    def __init__(self, model: RollingWorldModel) -> None:
        names = model.state_names
        self.history, self.hidden_size, self.head_size = model.history, model.hidden_size, model.head_size
        as_array = lambda values: np.ascontiguousarray(np.asarray(values, dtype=np.float32))
        self.mean = as_array(model.observation_mean_)
        self.std = as_array(model.observation_std_)
        self.change_std = as_array(model.change_std_)
        self.action_low, self.action_high = as_array(model.action_low), as_array(model.action_high)
        # p, v, g, h, f, c: where each sits in the model's columns
        self.columns = np.array([names.index(name) for name in IB_OBSERVATION_NAMES], dtype=np.int64)
        # The constants of the reference functions, read off them so that the two paths cannot drift apart.
        steps = apply_action_to_observation(np.zeros(N_OBSERVATIONS), np.ones(3))[1:4]
        unit = np.eye(N_OBSERVATIONS)
        self.steps = as_array(steps)
        self.costs = as_array([-ib_reward(unit[4]), -ib_reward(unit[5])])  # per unit of f, of c
        self._copy_weights(model)

    def _copy_weights(self, model: RollingWorldModel) -> None:
        """Pack each net's parameters, one row per unit (the slots: :func:`_gru_slots`, :func:`_head_slots`)."""
        hidden, n_nets, n_head = self.hidden_size, len(model.nets_), self.head_size
        self.features = np.full((n_nets, N_OBSERVATIONS), -1, dtype=np.int64)  # -1: a zero input
        self.gru = np.zeros((n_nets, hidden, _gru_slots(hidden)), dtype=np.float32)
        self.head = np.zeros((n_nets, n_head, _head_slots(hidden)), dtype=np.float32)
        self.output_bias = np.zeros(n_nets, dtype=np.float32)
        numpy = lambda tensor: tensor.detach().to(device="cpu", dtype=torch.float32).numpy()
        inputs, recurrent = 4, 4 + 3 * N_OBSERVATIONS
        for net, (module, features) in enumerate(zip(model.nets_, model._features)):
            gru, first, last = module.gru, module.head[0], module.head[2]
            n_features = len(features)
            self.features[net, :n_features] = features.cpu().numpy()
            cell = self.gru[net]
            input_bias, hidden_bias = numpy(gru.bias_ih_l0).reshape(3, hidden), numpy(gru.bias_hh_l0).reshape(3, hidden)
            cell[:, 0:2] = (input_bias[:2] + hidden_bias[:2]).T  # r and z: one bias each
            cell[:, 2], cell[:, 3] = input_bias[2], hidden_bias[2]  # n: apart, r multiplies one
            input_weights = numpy(gru.weight_ih_l0).reshape(3, hidden, n_features)  # PyTorch's gate order r, z, n
            hidden_weights = numpy(gru.weight_hh_l0).reshape(3, hidden, hidden)
            for gate in range(3):
                offset = inputs + gate * N_OBSERVATIONS
                cell[:, offset : offset + n_features] = input_weights[gate]
                cell[:, recurrent + gate * hidden : recurrent + (gate + 1) * hidden] = hidden_weights[gate]
            units = self.head[net]
            units[:, 0], units[:, 1] = numpy(first.bias), numpy(last.weight)[0]
            units[:, 2:] = numpy(first.weight)  # hidden state, then context
            self.output_bias[net] = numpy(last.bias)[0]

    def __call__(self, states: torch.Tensor, actions: torch.Tensor, *, history: int | None = None,
                 out: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Next states and rewards for contiguous float32 CPU ``states`` and (unclipped) ``actions``.

        ``history``: observations in the rows' window (default the model's; 1 for the rows of
        ``step_newest``, which hold the newest observation only). ``out``: a contiguous float32
        tensor of the states' shape, not overlapping them, to write the next states into.

        Not safe to call from several Python threads at once (numba's thread count is global).
        """
        import numba

        configure_numba_layer()  # before set_num_threads: that launches the workers
        numba.set_num_threads(max(1, min(kernel_threads(), numba.config.NUMBA_NUM_THREADS)))
        # Allocated by numpy, which asks Linux for huge pages on large arrays (madvise): the kernel's
        # first touch of a fresh 10^6-row result took 0.08 s instead of 0.36 s with torch's 4 KiB pages.
        if out is None:
            next_states = torch.from_numpy(np.empty(tuple(states.shape), dtype=np.float32))
        elif out.shape != states.shape or out.dtype != torch.float32 or not out.is_contiguous():
            raise ValueError(f"out must be a contiguous float32 tensor of shape {tuple(states.shape)}, "
                             f"got {out.dtype} {tuple(out.shape)}.")
        else:
            next_states = out
        rewards = torch.from_numpy(np.empty(len(states), dtype=np.float32))
        if len(states) == 0:
            return next_states, rewards
        _kernel(self.history if history is None else history, self.hidden_size, self.head_size)(
            states.numpy(), actions.numpy(), self.action_low, self.action_high, self.columns, self.steps,
            self.costs, self.mean, self.std, self.change_std, self.features, self.gru, self.head,
            self.output_bias, next_states.numpy(), rewards.numpy(),
        )
        return next_states, rewards


@lru_cache(maxsize=None)
def _kernel(history: int, hidden_size: int, head_size: int) -> Any:
    """Compile the step for these sizes (10-20 s once, then from numba's cache).

    The sizes are compile-time constants, so the loops over a unit's inputs unroll and each
    gate's sum stays in a register while LLVM vectorises over the block's rows. One unit per
    row loop: computing two at a time (eight sums in flight) spilled registers and ran three
    times slower. Each gate's sum gets a loop of its own, and the unit's nonlinearity another:
    one loop with all four sums and the unit took 0.155 s per 10^6 short rows, split 0.126 s
    (same sums in the same order, so the same bits).
    """
    from numba import njit, prange

    rows = ROWS_PER_BLOCK
    n_hidden, n_obs, n_context = hidden_size, N_OBSERVATIONS, N_CONTEXT
    n_head = head_size
    window = history * N_OBSERVATIONS  # the window's numbers; the hidden states follow
    recurrent_weights = 4 + 3 * n_obs  # a GRU unit's slots: 4 biases, its r, z, n input weights, then hidden weights
    unit_low, unit_high = np.float32(-1.0), np.float32(1.0)
    steering_low, steering_high = np.float32(0.0), np.float32(100.0)

    @njit(parallel=True, fastmath=_FAST_MATH, error_model="numpy", cache=True, nogil=True)
    def rolling_step(states, actions, action_low, action_high, columns, steps, costs, mean, std, change_std,
                     features, gru, head, output_bias, out, rewards):
        n_rows = states.shape[0]
        n_nets = gru.shape[0]
        n_blocks = (n_rows + rows - 1) // rows
        n_tasks = min(n_blocks, TASKS)
        per_task = (n_blocks + n_tasks - 1) // n_tasks
        f_column, c_column = columns[4], columns[5]
        for task in prange(n_tasks):
            current = np.zeros((n_obs, rows), dtype=np.float32)
            new = np.zeros((n_obs, rows), dtype=np.float32)
            context = np.zeros((n_context, rows), dtype=np.float32)
            inputs = np.zeros((n_nets, n_obs, rows), dtype=np.float32)  # unused features stay 0
            hidden = np.zeros((n_nets, n_hidden, rows), dtype=np.float32)
            next_hidden = np.zeros((n_nets, n_hidden, rows), dtype=np.float32)
            change = np.zeros(rows, dtype=np.float32)
            sums = np.zeros((4, rows), dtype=np.float32)
            for block in range(task * per_task, min(n_blocks, (task + 1) * per_task)):
                start = block * rows
                count = min(rows, n_rows - start)
                for r in range(count):  # read the block, clip the actions, shift the window
                    row = start + r
                    for k in range(n_obs):
                        current[k, r] = states[row, k]
                    for j in range(3):
                        context[j, r] = _clip(actions[row, j], action_low[j], action_high[j])
                    for net in range(n_nets):
                        for j in range(n_hidden):
                            hidden[net, j, r] = states[row, window + net * n_hidden + j]
                    for k in range(window - n_obs):
                        out[row, n_obs + k] = states[row, k]
                for k in range(n_obs):
                    for r in range(rows):
                        new[k, r] = current[k, r]
                for j in range(3):  # the steerings move by the action; the heads see them normalised
                    column = columns[1 + j]
                    for r in range(rows):
                        moved = _steer(current[column, r], context[j, r], steps[j], unit_low, unit_high,
                                       steering_low, steering_high)
                        new[column, r] = moved
                        context[3 + j, r] = (moved - mean[column]) / std[column]
                for net in range(n_nets):  # each head: its change of f or c
                    for r in range(rows):
                        change[r] = output_bias[net]
                    for j in range(n_head):
                        for r in range(rows):
                            total = head[net, j, 0]
                            for k in range(n_hidden):
                                total += head[net, j, 2 + k] * hidden[net, k, r]
                            for k in range(n_context):
                                total += head[net, j, 2 + n_hidden + k] * context[k, r]
                            change[r] += head[net, j, 1] * _relu(total)
                    column = columns[4 + net]
                    for r in range(rows):
                        new[column, r] = current[column, r] + change[r] * change_std[net]
                for net in range(n_nets):  # each GRU's input: its features of the new observation
                    for k in range(n_obs):
                        column = features[net, k]
                        if column >= 0:
                            for r in range(rows):
                                inputs[net, k, r] = (new[column, r] - mean[column]) / std[column]
                for net in range(n_nets):  # each GRU cell: each gate's sum in a loop of its own, then the unit
                    for j in range(n_hidden):
                        for gate in range(3):  # r and z read the input and the hidden state, n the input only
                            bias = gru[net, j, gate]
                            for r in range(rows):
                                total = bias
                                for k in range(n_obs):
                                    total += gru[net, j, 4 + gate * n_obs + k] * inputs[net, k, r]
                                if gate < 2:
                                    for k in range(n_hidden):
                                        total += gru[net, j, recurrent_weights + gate * n_hidden + k] * hidden[net, k, r]
                                sums[gate, r] = total
                        recurrent_bias = gru[net, j, 3]
                        for r in range(rows):  # n's hidden part, which the reset gate multiplies
                            total = recurrent_bias
                            for k in range(n_hidden):
                                total += gru[net, j, recurrent_weights + 2 * n_hidden + k] * hidden[net, k, r]
                            sums[3, r] = total
                        for r in range(rows):
                            next_hidden[net, j, r] = _gru_unit(sums[0, r], sums[1, r], sums[2, r], sums[3, r],
                                                               hidden[net, j, r])
                for r in range(count):  # write the new observation, the hidden states, the reward
                    row = start + r
                    for k in range(n_obs):
                        out[row, k] = new[k, r]
                    for net in range(n_nets):
                        for j in range(n_hidden):
                            out[row, window + net * n_hidden + j] = next_hidden[net, j, r]
                    rewards[row] = _reward(new[f_column, r], new[c_column, r], costs[0], costs[1])

    return rolling_step


def _gru_slots(hidden_size: int) -> int:
    """A GRU unit's numbers: biases of r, z, n (input), n (hidden); input weights of r, z, n; hidden weights."""
    return 4 + 3 * N_OBSERVATIONS + 3 * hidden_size


def _head_slots(hidden_size: int) -> int:
    """A head unit's numbers: its bias, its output weight, its weights on the hidden state and the context."""
    return 2 + hidden_size + N_CONTEXT


def _math_helpers() -> tuple[Any, ...]:
    """The kernel's scalar helpers, inlined into it by numba (``inline="always"``).

    Compiled as functions of their own, they left the full kernel's GRU loop scalar, four
    times slower (measured). Inlined, they take the kernel's fast-math flags.
    """
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic

    @intrinsic
    def float_from_bits(typingctx: Any, bits: Any) -> Any:
        """The float32 whose bit pattern is the int32 ``bits`` (LLVM ``bitcast``, vectorisable)."""
        def codegen(context: Any, builder: Any, signature: Any, arguments: Any) -> Any:
            return builder.bitcast(arguments[0], ir.FloatType())
        return types.float32(types.int32), codegen

    @intrinsic
    def rounded_product(typingctx: Any, left: Any, right: Any) -> Any:
        """``left * right`` rounded to float32 before any addition, as torch rounds it.

        With the kernel's ``contract`` flag LLVM would fuse the product into the next addition
        (one rounding instead of two). numba's fast-math pass leaves an instruction that has
        a flag alone, and ``nsz`` changes no value but a zero's sign.
        """
        def codegen(context: Any, builder: Any, signature: Any, arguments: Any) -> Any:
            return builder.fmul(arguments[0], arguments[1], flags=("nsz",))
        return types.float32(types.float32, types.float32), codegen

    low, high = np.float32(-87.0), np.float32(88.0)  # 2^n stays a normal float32
    log2e = np.float32(1.4426950408889634)
    ln2_high = np.float32(0.693145751953125)  # few mantissa bits: n * ln2_high is exact
    ln2_low = np.float32(0.6931471805599453 - 0.693145751953125)
    half, zero = np.float32(0.5), np.float32(0.0)
    # Taylor coefficients 1/k!: on |r| <= ln2 / 2 the degree-7 remainder is below 1e-8.
    taylor = tuple(np.float32(1.0 / factorial) for factorial in (5040.0, 720.0, 120.0, 24.0, 6.0, 2.0, 1.0, 1.0))
    c7, c6, c5, c4, c3, c2, c1, c0 = taylor
    bias, shift = np.int32(127), np.int32(23)

    @njit(fastmath=_FAST_MATH, inline="always")
    def exp(x: float) -> float:
        """exp of a float32 (relative error below 1e-7, measured): x = n ln2 + r, exp(r) by
        Horner, times 2^n from its bits.

        Arguments are clamped to [-87, 88] (a NaN stays NaN: comparisons with it are false).
        """
        clamped = min(max(x, low), high)  # a NaN stays NaN (see clip) and carries through r ...
        n = np.floor(min(max(low, x), high) * log2e + half)  # ... but n must be a number: low for a NaN
        r = (clamped - n * ln2_high) - n * ln2_low
        polynomial = ((((((c7 * r + c6) * r + c5) * r + c4) * r + c3) * r + c2) * r + c1) * r + c0
        return polynomial * float_from_bits((np.int32(n) + bias) << shift)

    one, two = np.float32(1.0), np.float32(2.0)

    @njit(fastmath=_FAST_MATH, inline="always")
    def gru_unit(reset: float, update: float, candidate: float, recurrent: float, hidden: float) -> float:
        """A GRU unit's next state from its gate sums (PyTorch's equations; tanh(y) = 1 - 2 / (1 + e^2y))."""
        reset = one / (one + exp(-reset))
        update = one / (one + exp(-update))
        candidate = one - two / (one + exp(two * (candidate + reset * recurrent)))
        return (one - update) * candidate + update * hidden

    @njit(inline="always")
    def relu(value: float) -> float:
        """max(value, 0) like torch.relu: a NaN stays NaN."""
        return max(value, zero)

    @njit(inline="always")
    def clip(value: float, low: float, high: float) -> float:
        """``value`` clipped to [low, high] like torch.clamp: a NaN stays NaN.

        As with Python's ``max`` and ``min``, which numba follows, a later argument replaces
        the first only when it is greater (smaller), and no comparison with a NaN is true.
        """
        return min(max(value, low), high)

    @njit(inline="always")
    def steer(steering: float, action: float, step: float, unit_low: float, unit_high: float,
              low: float, high: float) -> float:
        """``apply_action_to_observation`` for one steering: clip the action, move, clip to [0, 100],
        rounded as torch rounds it."""
        return clip(steering + rounded_product(step, clip(action, unit_low, unit_high)), low, high)

    @njit(inline="always")
    def reward(fatigue: float, consumption: float, fatigue_cost: float, consumption_cost: float) -> float:
        """``ib_reward`` of the new observation, rounded as torch rounds it."""
        return -rounded_product(consumption_cost, consumption) - rounded_product(fatigue_cost, fatigue)

    return exp, gru_unit, relu, clip, steer, reward


_exp, _gru_unit, _relu, _clip, _steer, _reward = _math_helpers()
