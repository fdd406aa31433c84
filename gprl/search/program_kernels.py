"""The compiled passes of :class:`~gprl.search.programs.TreePrograms`: run the programs, scatter
their outputs.

Leaves cost no pass of their own. Half the nodes of a tree are leaves, and a register per leaf
meant a pass over the rows per leaf: a copy of an input column or a fill with a constant,
written to be read once by its parent. Here

* a variable leaf names the column's own register row: a task copies a column in when a
  program of a new group first reads it, and every later leaf of that column in that group
  reads the same row (a regression population shares one group, so each column is copied once
  per task);
* a constant leaf only records its value, and ``+ − × ÷ > <`` with a constant operand read
  the value instead of a register; any other operation (``abs``, ``if``, ``and``, ...) gets
  the constant written into the leaf's register first, as before.

For a regression error the trees' outputs need not be stored at all: a program that computes a
tree's output may add the tree's loss over its rows to a total instead
(:meth:`~gprl.search.programs.TreePrograms.add_losses`). Its rows are summed in
``LOSS_LANES`` interleaved partial sums (row r into lane r mod 8, the lanes then added pairwise;
:func:`loss_helpers`): one float64 sum in row order waits four cycles per row for the previous
addition, longer than the tree takes to compute the row. :mod:`gprl.regression.fitness` sums stored outputs in the
same order.

Each node still computes the same float32 operation on the same values, so every output is
the one the kernel gave with a register per leaf, bit for bit (tests hold the kernel against
the torch interpreter).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from gprl.search.programs import (
    ABS, ADD, AND, CONSTANT, DIV, EXTERNAL, GT, IF, LT, MUL, OR, SUB, TANH, TANH_CLIP, TANH_LINEAR, TANH_P, TANH_Q,
    TASKS, VARIABLE,
)

LOSS_LANES = 8  # partial sums of a tree's losses (see the module docstring); the reduction adds them pairwise
# What a register holds (``kind``): rows of values, or only the index of a constant.
_ROWS, _CONSTANT = 0, 1


@lru_cache(maxsize=None)
def program_kernel() -> Any:
    """Compile the program kernel (a few seconds, once; cached on disk by numba)."""
    from numba import njit, prange

    # The loss helpers are module globals: a kernel calling a closure's kernels is compiled again
    # in every process (numba cannot cache it). No fastmath: every node rounds once, as its torch
    # form does. The numpy error model: no
    # division-by-zero check (the protected division never divides by zero), which kept the
    # division's loop scalar, ten times slower.
    @njit(parallel=True, cache=True, nogil=True, error_model="numpy")
    def run_programs(inputs, row_starts, row_counts, code, constants, starts, stops, roots, sinks, groups, programs, widest, epsilon,
                     externals, sink, targets, low, high, absolute, totals, finite):
        n_programs = programs.shape[0]
        n_inputs = inputs.shape[1]
        width = sink.shape[1]
        n_tasks = min(n_programs, TASKS)
        per_task = (n_programs + n_tasks - 1) // n_tasks
        for task in prange(n_tasks):
            # rows 0 .. widest-1: the nodes' registers; widest + c: input column c of group loaded[c]
            registers = np.empty((widest + n_inputs, width), dtype=np.float32)
            loaded = np.full(n_inputs, -1, dtype=np.int64)
            row_of = np.zeros(widest, dtype=np.int64)  # the register row a node's value is in
            kind = np.zeros(widest, dtype=np.int64)
            held = np.zeros(widest, dtype=np.float32)  # a constant node's value
            losses = np.empty(width + LOSS_LANES)
            for item in range(task * per_task, min(n_programs, (task + 1) * per_task)):
                program = programs[item]
                group = groups[program]
                base, n_rows = row_starts[group], row_counts[group]
                for instruction in range(starts[program], stops[program]):
                    operation = code[instruction, 0]
                    node = code[instruction, 1]
                    if operation == VARIABLE:
                        column = code[instruction, 2]
                        if loaded[column] != group:
                            column_row = registers[widest + column]
                            for r in range(n_rows):
                                column_row[r] = inputs[base + r, column]
                            loaded[column] = group
                        row_of[node] = widest + column
                        kind[node] = _ROWS
                        continue
                    if operation == CONSTANT:
                        held[node] = constants[code[instruction, 2]]
                        row_of[node] = node
                        kind[node] = _CONSTANT
                        continue
                    row_of[node] = node
                    kind[node] = _ROWS
                    target = registers[node]
                    if operation == EXTERNAL:
                        source = externals[code[instruction, 2]]
                        for r in range(n_rows):
                            target[r] = source[r]
                        continue
                    first, second = code[instruction, 2], code[instruction, 3]
                    if operation == ADD or operation == SUB or operation == MUL or operation == DIV or operation == GT or operation == LT:
                        if kind[second] == _CONSTANT and kind[first] == _ROWS:  # a (op) value
                            a = registers[row_of[first]]
                            value = held[second]
                            if operation == ADD:
                                for r in range(n_rows):
                                    target[r] = a[r] + value
                            elif operation == SUB:
                                for r in range(n_rows):
                                    target[r] = a[r] - value
                            elif operation == MUL:
                                for r in range(n_rows):
                                    target[r] = a[r] * value
                            elif operation == DIV:
                                if abs(value) > epsilon:
                                    for r in range(n_rows):
                                        target[r] = a[r] / value
                                else:
                                    for r in range(n_rows):
                                        target[r] = np.float32(1.0)
                            elif operation == GT:
                                for r in range(n_rows):
                                    target[r] = np.float32(1.0) if a[r] > value else np.float32(0.0)
                            else:
                                for r in range(n_rows):
                                    target[r] = np.float32(1.0) if a[r] < value else np.float32(0.0)
                            continue
                        if kind[first] == _CONSTANT and kind[second] == _ROWS:  # value (op) b
                            value = held[first]
                            b = registers[row_of[second]]
                            if operation == ADD:
                                for r in range(n_rows):
                                    target[r] = value + b[r]
                            elif operation == SUB:
                                for r in range(n_rows):
                                    target[r] = value - b[r]
                            elif operation == MUL:
                                for r in range(n_rows):
                                    target[r] = value * b[r]
                            elif operation == DIV:
                                for r in range(n_rows):
                                    quotient = value / b[r]
                                    target[r] = quotient if abs(b[r]) > epsilon else np.float32(1.0)
                            elif operation == GT:
                                for r in range(n_rows):
                                    target[r] = np.float32(1.0) if value > b[r] else np.float32(0.0)
                            else:
                                for r in range(n_rows):
                                    target[r] = np.float32(1.0) if value < b[r] else np.float32(0.0)
                            continue
                    n_arguments = 1 if operation == ABS or operation == TANH else (3 if operation == IF else 2)
                    for slot in range(n_arguments):  # operations without a constant form read registers
                        argument = code[instruction, 2 + slot]
                        if kind[argument] == _CONSTANT:
                            filled = registers[argument]
                            value = held[argument]
                            for r in range(n_rows):
                                filled[r] = value
                            kind[argument] = _ROWS
                    a = registers[row_of[first]]
                    if operation == ABS:
                        for r in range(n_rows):
                            target[r] = abs(a[r])
                        continue
                    if operation == TANH:  # x P(x²) / Q(x²) on [-7.9, 7.9]: relative error < 4e-7
                        for r in range(n_rows):
                            x = min(max(a[r], -TANH_CLIP), TANH_CLIP)
                            s = x * x
                            p = TANH_P[6]
                            for k in range(5, -1, -1):
                                p = p * s + TANH_P[k]
                            q = TANH_Q[3]
                            for k in range(2, -1, -1):
                                q = q * s + TANH_Q[k]
                            target[r] = a[r] if abs(a[r]) < TANH_LINEAR else x * p / q
                        continue
                    b = registers[row_of[second]]
                    if operation == ADD:
                        for r in range(n_rows):
                            target[r] = a[r] + b[r]
                    elif operation == SUB:
                        for r in range(n_rows):
                            target[r] = a[r] - b[r]
                    elif operation == MUL:
                        for r in range(n_rows):
                            target[r] = a[r] * b[r]
                    elif operation == DIV:
                        for r in range(n_rows):
                            quotient = a[r] / b[r]
                            target[r] = quotient if abs(b[r]) > epsilon else np.float32(1.0)
                    elif operation == IF:
                        c = registers[row_of[code[instruction, 4]]]
                        for r in range(n_rows):  # both branches loaded first: then the loop vectorises
                            then, otherwise = b[r], c[r]
                            target[r] = then if a[r] != np.float32(0.0) else otherwise
                    elif operation == GT:
                        for r in range(n_rows):
                            target[r] = np.float32(1.0) if a[r] > b[r] else np.float32(0.0)
                    elif operation == LT:
                        for r in range(n_rows):
                            target[r] = np.float32(1.0) if a[r] < b[r] else np.float32(0.0)
                    elif operation == AND:  # both operands compared first: no short circuit, a vector loop
                        for r in range(n_rows):
                            left, right = a[r] != np.float32(0.0), b[r] != np.float32(0.0)
                            target[r] = np.float32(1.0) if left & right else np.float32(0.0)
                    elif operation == OR:
                        for r in range(n_rows):
                            left, right = a[r] != np.float32(0.0), b[r] != np.float32(0.0)
                            target[r] = np.float32(1.0) if left | right else np.float32(0.0)
                root = roots[program]
                if kind[root] == _CONSTANT:  # a tree that is one constant
                    filled = registers[root]
                    value = held[root]
                    for r in range(n_rows):
                        filled[r] = value
                result = registers[row_of[root]]
                tree = sinks[program]
                if tree < totals.shape[0]:  # a tree's output, reduced to its loss instead of stored
                    _row_losses(losses, result[:n_rows], targets[base:base + n_rows], low, high, absolute)
                    chunk = _lane_sum(losses, n_rows)
                    totals[tree] += chunk
                    finite[tree] = finite[tree] and np.isfinite(chunk)
                else:
                    out = sink[tree]
                    for r in range(n_rows):
                        out[r] = result[r]

    return run_programs


@lru_cache(maxsize=None)
def loss_helpers() -> tuple[Any, Any]:
    """The rows' losses and the lanes' sum, inlined into the kernels that reduce losses (here
    and :mod:`gprl.regression.fitness`), so both sum alike.

    ``row_losses``: per row ``|clip(y) - target|`` or its square, plus ``y - y`` (0 for a
    finite ``y``, NaN otherwise), so a sum is finite exactly when every prediction was (float64
    squares of float32 values cannot overflow). ``lane_sum``: row r into lane r mod
    ``LOSS_LANES``, the lanes added pairwise. The loss pass is elementwise and the lanes are
    independent chains, so LLVM vectorises the one and the processor overlaps the other.

    The metric is a constant within each loss loop. With ``absolute`` tested per row the loop
    did not vectorise inside the program kernel, and the loss cost more than a tree of 15
    additions: 1,000 trees ``add(x, y)`` on 70,000 rows took 1.64 ns per tree and row, 0.36 ns
    with the metric hoisted (2 threads, a 2.6 GHz Xeon). The values are the same bit for bit.
    """
    from numba import njit

    @njit(inline="always", error_model="numpy")
    def row_loss(prediction, target, low, high, absolute):
        value = np.float64(prediction)
        residual = min(max(value, low), high) - target
        return (abs(residual) if absolute else residual * residual) + (value - value)

    @njit(inline="always", error_model="numpy")
    def row_losses(losses, predictions, targets, low, high, absolute):  # losses[r] for r < len(predictions)
        if absolute:
            for r in range(predictions.shape[0]):
                losses[r] = row_loss(predictions[r], targets[r], low, high, True)
        else:
            for r in range(predictions.shape[0]):
                losses[r] = row_loss(predictions[r], targets[r], low, high, False)

    @njit(inline="always", error_model="numpy")
    def lane_sum(losses, n_rows):  # losses: room for n_rows + LOSS_LANES
        blocks = -(-n_rows // LOSS_LANES) * LOSS_LANES  # the last block padded with zeros, which add nothing
        for r in range(n_rows, blocks):
            losses[r] = 0.0
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for r in range(0, blocks, LOSS_LANES):
            s0 += losses[r]
            s1 += losses[r + 1]
            s2 += losses[r + 2]
            s3 += losses[r + 3]
            s4 += losses[r + 4]
            s5 += losses[r + 5]
            s6 += losses[r + 6]
            s7 += losses[r + 7]
        return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))

    return row_losses, lane_sum


@lru_cache(maxsize=None)
def scatter_kernel() -> Any:
    """Copy the trees' sink rows into the row-major outputs of :meth:`TreePrograms.evaluate_segments`."""
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True)
    def scatter(sink, output_rows, output_groups, starts, counts, outputs):
        n_outputs = outputs.shape[1]
        for item in prange(output_rows.shape[0]):
            group = output_groups[item]
            column = item % n_outputs
            source = sink[output_rows[item]]
            base = starts[group]
            for r in range(counts[group]):
                outputs[base + r, column] = source[r]

    return scatter


@lru_cache(maxsize=None)
def stored_loss_kernel() -> Any:
    """One pass over a chunk's predictions per tree: clip, residual, |r| or r², finiteness.

    For populations without :meth:`TreePrograms.add_losses
    <gprl.search.programs.TreePrograms.add_losses>` (the torch interpreter); summed as it sums,
    so both paths give the same errors.
    """
    from numba import njit, prange

    @njit(parallel=True, cache=True, nogil=True, error_model="numpy")
    def accumulate(predictions, targets, low, high, absolute, total, finite):
        n_rows = predictions.shape[1]
        for tree in prange(predictions.shape[0]):
            losses = np.empty(n_rows + LOSS_LANES)
            _row_losses(losses, predictions[tree], targets, low, high, absolute)
            chunk = _lane_sum(losses, n_rows)
            total[tree] += chunk
            finite[tree] = finite[tree] and np.isfinite(chunk)

    return accumulate


_row_losses, _lane_sum = loss_helpers()
