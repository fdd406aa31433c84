"""A compiled CPU kernel for stacked small MLPs: every row's whole forward pass in cache.

The torch kernel (:class:`gprl.models.fused.FusedMLPKernel`) runs layer by layer: each
``bmm`` writes a chunk of activations that the next ``relu_`` and ``bmm`` read back, so on a
CPU the paper's 10-unit nets are bound by memory traffic, not arithmetic (~15 % of matmul
peak). Here numba compiles one loop nest that takes a block of rows through all layers
of all nets while the block's activations (a few KiB) stay in L1: inputs are read once,
outputs written once. On the 2-core development machine the cart-pole model's nets took
27.6 ms per 10^6 rows this way against 45.1 ms for the torch kernel, measured alternately
in one run (``gprl bench`` reports both backends' whole model step).

The loops over the rows of a block are innermost, so LLVM vectorises them (AVX2/AVX-512);
blocks are spread over threads with ``prange`` (how many, and on which threading layer, is
:mod:`gprl.threads`'s choice). Each row is computed in a fixed order, so
results do not depend on the number of threads. numba is optional: without it,
:func:`available` is false and the torch kernel is used.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from gprl.threads import configure_numba_layer, kernel_threads

ROWS_PER_BLOCK = 256  # measured: 64 rows ran ~1.6x and 1024 rows ~1.2x slower (2-core AVX-512)
TASKS = 64  # groups of blocks handed to the threads; each allocates its scratch once
# Only value-safe fast-math flags: fused multiply-add, so the row loops vectorise; no
# "nnan"/"ninf", so nan and inf propagate as in the torch kernel.
# No "reassoc" either: each output is summed in a fixed order, whatever the vector width.
_FAST_MATH = {"contract", "nsz", "arcp"}


def available() -> bool:
    """Whether numba is installed, so that :class:`CompiledMLPs` can be used."""
    return importlib.util.find_spec("numba") is not None


class CompiledMLPs:
    """Stacked MLPs with folded normalisation, evaluated by the compiled kernel on CPU tensors.

    Args:
        weights: per layer ``(n_nets, out, in)`` float64, input normalisation already folded
            into the first layer and output de-normalisation into the last (``out`` = 1).
        biases: per layer ``(n_nets, out)``, folded the same way.
        input_low, input_high: ``(n_inputs,)`` clip bounds applied to the raw inputs.
    """

    def __init__(
        self,
        weights: list[torch.Tensor],
        biases: list[torch.Tensor],
        input_low: np.ndarray,
        input_high: np.ndarray,
    ) -> None:
        self.n_nets = int(weights[0].shape[0])
        widest = max(int(weights[0].shape[2]), *(int(w.shape[1]) for w in weights))
        self.width = widest  # the kernel is compiled for this width ...
        self.n_inputs = int(weights[0].shape[2])  # ... and input count
        n_layers = len(weights)
        self.weights = np.zeros((n_layers, self.n_nets, widest, widest), dtype=np.float32)
        self.biases = np.zeros((n_layers, self.n_nets, widest), dtype=np.float32)
        for layer, (weight, bias) in enumerate(zip(weights, biases)):
            n_out, n_in = weight.shape[1], weight.shape[2]
            self.weights[layer, :, :n_out, :n_in] = weight.numpy()
            self.biases[layer, :, :n_out] = bias.numpy()
        self.input_low = np.asarray(input_low, dtype=np.float32)
        self.input_high = np.asarray(input_high, dtype=np.float32)

    def __call__(
        self, first: torch.Tensor, second: torch.Tensor, residual: torch.Tensor | None
    ) -> torch.Tensor:
        """Net outputs ``(rows, n_nets)`` (plus ``residual``) on the columns of ``first | second``.

        All tensors are contiguous float32 on the CPU; ``second`` may have no columns. Not
        safe to call from several Python threads at once (like the torch kernel).
        """
        import numba

        configure_numba_layer()  # before set_num_threads: that launches the workers
        numba.set_num_threads(max(1, min(kernel_threads(), numba.config.NUMBA_NUM_THREADS)))
        n_rows = int(first.shape[0])
        output = torch.empty(n_rows, self.n_nets, dtype=torch.float32)
        if n_rows == 0:
            return output
        add = residual is not None
        _kernel(self.width, self.n_inputs)(
            first.numpy(), second.numpy(), self.input_low, self.input_high,
            self.weights, self.biases,
            residual.numpy() if add else output.numpy(), add, output.numpy(),
        )
        return output


@lru_cache(maxsize=None)
def _kernel(width: int, n_inputs: int) -> Any:
    """Compile the kernel for nets at most ``width`` wide on ``n_inputs`` inputs (a few
    seconds, once per pair).

    ``width`` is a compile-time constant, so LLVM unrolls the loop over a node's inputs and
    keeps each output's accumulator in a register while it vectorises over the block's rows:
    one load per multiply-add instead of a load, a multiply-add and a store. Narrower layers
    are zero-padded to ``width``; padded terms add exact zeros, and every output is still
    summed bias first, then input 0, 1, ... (no reassociation), so the results are those of
    the layer-by-layer loop this replaced, bit for bit. The first layer sums over the
    ``n_inputs`` real inputs only (a mountain-car net has 3 of 10: 23 % fewer multiply-adds
    per row; 16 % for cart-pole); the padding it skips would only add exact zeros.
    """
    from numba import njit, prange

    rows = ROWS_PER_BLOCK  # compile-time constants: LLVM vectorises the row loops
    wide = width
    n_in = n_inputs

    @njit(parallel=True, fastmath=_FAST_MATH, cache=True, nogil=True)
    def stacked_mlps(first, second, low, high, weights, biases, residual, add, out):
        n_rows = first.shape[0]
        n_first, n_second = first.shape[1], second.shape[1]
        n_layers = weights.shape[0]
        n_nets = weights.shape[1]
        n_blocks = (n_rows + rows - 1) // rows
        # One task per group of blocks, so that each task allocates its scratch once.
        n_tasks = min(n_blocks, TASKS)
        per_task = (n_blocks + n_tasks - 1) // n_tasks
        for task in prange(n_tasks):
            inputs = np.zeros((wide, rows), dtype=np.float32)  # rows past the inputs stay 0
            even = np.zeros((wide, rows), dtype=np.float32)
            odd = np.zeros((wide, rows), dtype=np.float32)
            final = np.zeros(rows, dtype=np.float32)
            for block in range(task * per_task, min(n_blocks, (task + 1) * per_task)):
                start = block * rows
                count = min(rows, n_rows - start)
                for r in range(count):  # gather, clip and transpose the block's inputs
                    for k in range(n_first):
                        inputs[k, r] = min(max(first[start + r, k], low[k]), high[k])
                    for k in range(n_second):
                        j = n_first + k
                        inputs[j, r] = min(max(second[start + r, k], low[j]), high[j])
                for net in range(n_nets):
                    source = inputs
                    for layer in range(n_layers - 1):  # hidden layers, ReLU
                        target = even if layer % 2 == 0 else odd
                        for j in range(wide):
                            bias = biases[layer, net, j]
                            if layer == 0:  # only the real inputs: the padding would add zeros
                                for r in range(rows):
                                    total = bias
                                    for k in range(n_in):
                                        total += weights[0, net, j, k] * source[k, r]
                                    target[j, r] = max(total, 0.0)
                                continue
                            for r in range(rows):
                                total = bias
                                for k in range(wide):
                                    total += weights[layer, net, j, k] * source[k, r]
                                target[j, r] = max(total, 0.0)
                        source = target
                    last = n_layers - 1  # one linear output per net, vectorised over the block ...
                    bias = biases[last, net, 0]
                    for r in range(rows):
                        total = bias
                        for k in range(wide):
                            total += weights[last, net, 0, k] * source[k, r]
                        final[r] = total
                    for r in range(count):  # ... then stored into its strided column
                        if add:
                            out[start + r, net] = final[r] + residual[start + r, net]
                        else:
                            out[start + r, net] = final[r]

    return stacked_mlps
