"""Many small MLPs on the same inputs, trained as one module and evaluated as one fused kernel.

The paper's world model is one small MLP per state variable (three hidden layers of ten
ReLU units each). Policy search steps the model about 10^5 times per generation on up to
a million rows, so evaluation speed matters more than anything else here.

Layout. The nets are stacked: layer ``l`` of all ``n_nets`` nets is one tensor
``(n_nets, out, in)``. Training (:class:`StackedMLPs`) runs through autograd on these
stacked parameters. Inference (:class:`FusedMLPKernel`) uses a *feature-major* layout:
activations are ``(n_nets, units, rows)``, so that the first layer is one matrix product over
all nets, ``(n_nets * h1, n_in) @ X`` with ``X`` of shape ``(n_in, rows)``, and every
later layer is one ``torch.bmm`` of ``(n_nets, h_out, h_in) @ (n_nets, h_in, rows)``.
On a 2-core CPU this was several times faster than separate modules, a row-major batched
product or block-diagonal weights (measured; see ``gprl.cli.timers``).

Further tricks in the kernel, each measured to help:

* input normalisation and output de-normalisation are folded into the first and last
  weights, so they cost nothing at run time;
* biases are folded in too: every layer gets one extra constant unit that stays 1 through
  ReLU, so each layer is a bias-free ``mm``/``bmm`` (``baddbmm`` with a broadcast bias
  cost about 50 % more than ``bmm``);
* rows are processed in chunks (16,384 by default) whose activations stay in the CPU
  caches, into buffers that are allocated once and reused, with in-place ``relu_``.

Backends. Even so the torch kernel is bound by memory traffic between layers. On the CPU,
with numba installed, the default ``backend="auto"`` uses the compiled kernel of
:mod:`gprl.models.compiled_kernel` instead (same folded weights, all layers of a block of
rows in L1; about 1.6 times as fast); on a GPU, or with ``backend="torch"``, the torch kernel.
The two agree to float32 rounding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from gprl.models import compiled_kernel
from gprl.models.compiled_kernel import CompiledMLPs

BACKENDS = ("auto", "compiled", "torch")


class StackedMLPs(nn.Module):
    """``n_nets`` independent MLPs with the same input and one output each, for training.

    Parameter ``weights[l]`` has shape ``(n_nets, out_l, in_l)`` and ``biases[l]``
    ``(n_nets, out_l)``: every parameter's leading dimension is the net, so net ``i``'s
    parameters are the slices ``[i]`` (early stopping keeps the best slice of each net).
    """

    def __init__(
        self,
        n_inputs: int,
        n_nets: int,
        hidden_sizes: Sequence[int],
        *,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.n_inputs = int(n_inputs)
        self.n_nets = int(n_nets)
        self.hidden_sizes = tuple(int(size) for size in hidden_sizes)
        sizes = [self.n_inputs, *self.hidden_sizes, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # The default initialisation of nn.Linear: U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
            bound = 1.0 / math.sqrt(fan_in)
            weight = torch.empty(self.n_nets, fan_out, fan_in, device=device)
            bias = torch.empty(self.n_nets, fan_out, device=device)
            weight.uniform_(-bound, bound, generator=generator)
            bias.uniform_(-bound, bound, generator=generator)
            self.weights.append(nn.Parameter(weight))
            self.biases.append(nn.Parameter(bias))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Outputs ``(batch, n_nets)`` of every net on normalised ``inputs`` ``(batch, n_inputs)``."""
        batch = inputs.shape[0]
        first_weight, first_bias = self.weights[0], self.biases[0]
        units = first_weight.shape[1]
        hidden = torch.addmm(
            first_bias.reshape(-1, 1), first_weight.reshape(-1, self.n_inputs), inputs.T
        ).view(self.n_nets, units, batch)
        for weight, bias in zip(self.weights[1:], self.biases[1:]):
            hidden = torch.baddbmm(bias.unsqueeze(-1), weight, torch.relu(hidden))
        return hidden.squeeze(1).T

    def net_parameters(self, net: int) -> list[torch.Tensor]:
        """Views of net ``net``'s parameters (for per-net early stopping)."""
        return [parameter[net] for parameter in [*self.weights, *self.biases]]

    def to_modules(self) -> list[nn.Sequential]:
        """Copies of the nets as ordinary ``nn.Sequential`` modules, one per net.

        The unfused reference that tests compare the fused kernel with.
        """
        modules = []
        for net in range(self.n_nets):
            layers: list[nn.Module] = []
            for index, (weight, bias) in enumerate(zip(self.weights, self.biases)):
                linear = nn.Linear(weight.shape[2], weight.shape[1])
                with torch.no_grad():
                    linear.weight.copy_(weight[net])
                    linear.bias.copy_(bias[net])
                layers.append(linear)
                if index < len(self.weights) - 1:
                    layers.append(nn.ReLU())
            modules.append(nn.Sequential(*layers))
        return modules


class FusedMLPKernel:
    """Inference-only evaluation of stacked MLPs on raw (unnormalised) inputs.

    ``kernel([states, actions])`` returns ``output_shift + output_scale * net(z)`` for every
    net, where ``z = (x - input_shift) / input_scale`` and ``x`` is the concatenation of the
    input blocks, first clipped to ``[input_low, input_high]`` if given (the action bounds;
    ±inf for states); with ``residual=...`` that tensor is added (next state = state + delta).
    ``backend`` picks the implementation: ``"compiled"`` (numba, CPU), ``"torch"`` or
    ``"auto"`` (compiled when on the CPU and numba is installed). Not thread-safe: one
    kernel reuses its scratch buffers across calls.
    """

    def __init__(
        self,
        weights: Sequence[torch.Tensor],
        biases: Sequence[torch.Tensor],
        *,
        input_shift: np.ndarray | torch.Tensor,
        input_scale: np.ndarray | torch.Tensor,
        output_shift: np.ndarray | torch.Tensor,
        output_scale: np.ndarray | torch.Tensor,
        input_low: np.ndarray | torch.Tensor | None = None,
        input_high: np.ndarray | torch.Tensor | None = None,
        chunk_size: int = 16_384,
        device: torch.device | str = "cpu",
        backend: str = "auto",
    ) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive number of rows, got {chunk_size!r}.")
        self.chunk_size = int(chunk_size)
        self.device = torch.device(device)
        self.n_nets = int(weights[0].shape[0])
        self.n_inputs = int(weights[0].shape[2])
        self.backend = _resolve_backend(backend, self.device)
        folded_weights, folded_biases = _folded_layers(
            [weight.detach().double().cpu() for weight in weights],
            [bias.detach().double().cpu() for bias in biases],
            _as_double(input_shift),
            _as_double(input_scale),
            _as_double(output_shift),
            _as_double(output_scale),
        )
        self.n_weights = int(sum(weight[0].numel() for weight in weights) * self.n_nets)
        low = np.full(self.n_inputs, -np.inf) if input_low is None else np.asarray(input_low, dtype=np.float64)
        high = np.full(self.n_inputs, np.inf) if input_high is None else np.asarray(input_high, dtype=np.float64)
        self._compiled = None
        if self.backend == "compiled":
            self._compiled = CompiledMLPs(folded_weights, folded_biases, low, high)
            return
        # The torch kernel: bias-folded layers, optional clipping, reused chunk buffers.
        self.layers = [
            layer.to(device=self.device, dtype=torch.float32).contiguous()
            for layer in _augmented_layers(folded_weights, folded_biases)
        ]
        self._clip = None
        if input_low is not None or input_high is not None:
            self._clip = (
                torch.as_tensor(low, dtype=torch.float32, device=self.device),
                torch.as_tensor(high, dtype=torch.float32, device=self.device),
            )
        self._buffers: dict[int, list[torch.Tensor]] = {}

    @property
    def flops_per_row(self) -> int:
        """Multiply-adds times two of the nets' own weights (without the folded extras)."""
        return 2 * self.n_weights

    def __call__(
        self, inputs: Sequence[torch.Tensor], *, residual: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Evaluate every net on rows made of the column blocks ``inputs``; float32 ``(rows, n_nets)``."""
        n_rows = int(inputs[0].shape[0])
        widths = [int(block.shape[1]) for block in inputs]
        if sum(widths) != self.n_inputs:
            raise ValueError(
                f"the input blocks have {sum(widths)} columns in all ({widths}), but the nets "
                f"take {self.n_inputs} inputs."
            )
        if self._compiled is not None:
            return self._compiled(*_two_blocks(inputs), None if residual is None else _cpu_float32(residual))
        if residual is not None:
            residual = residual.to(device=self.device, dtype=torch.float32)
        output = torch.empty(n_rows, self.n_nets, dtype=torch.float32, device=self.device)
        with torch.no_grad():
            for start in range(0, n_rows, self.chunk_size):
                stop = min(start + self.chunk_size, n_rows)
                deltas = self._chunk([block[start:stop] for block in inputs], widths, stop - start)
                if residual is None:
                    output[start:stop].copy_(deltas.T)
                else:
                    torch.add(residual[start:stop], deltas.T, out=output[start:stop])
        return output

    def _chunk(self, blocks: list[torch.Tensor], widths: list[int], n_rows: int) -> torch.Tensor:
        """Outputs ``(n_nets, n_rows)`` for one chunk; a view of a reused buffer."""
        buffers = self._scratch(n_rows)
        design = buffers[0]  # (n_rows, n_inputs + 1); the last column is the constant 1
        column = 0
        for block, width in zip(blocks, widths):
            design[:, column : column + width].copy_(block)  # also casts to float32
            column += width
        if self._clip is not None:
            # Clipping here, on a chunk that is in cache, is nearly free (a full pass was ~1 ms per 10^6 rows).
            design[:, : self.n_inputs].clamp_(min=self._clip[0], max=self._clip[1])
        first = self.layers[0]
        if len(self.layers) == 1:
            return torch.mm(first, design.T, out=buffers[1])
        hidden = torch.mm(first, design.T, out=buffers[1]).relu_()
        hidden = hidden.view(self.n_nets, -1, n_rows)
        for index, layer in enumerate(self.layers[1:], start=2):
            hidden = torch.bmm(layer, hidden, out=buffers[index])
            if index < len(self.layers):
                hidden.relu_()
        return hidden.view(self.n_nets, n_rows)

    def _scratch(self, n_rows: int) -> list[torch.Tensor]:
        """Per-layer buffers for chunks of ``n_rows``; kept for full chunks and the last size."""
        if n_rows not in self._buffers:
            if len(self._buffers) > 2:
                # Keep the full-chunk buffers and at most one tail size.
                for key in [key for key in self._buffers if key != self.chunk_size]:
                    del self._buffers[key]
            options = {"dtype": torch.float32, "device": self.device}
            design = torch.empty(n_rows, self.n_inputs + 1, **options)
            design[:, -1] = 1.0
            buffers = [design, torch.empty(self.layers[0].shape[0], n_rows, **options)]
            for layer in self.layers[1:]:
                buffers.append(torch.empty(self.n_nets, layer.shape[1], n_rows, **options))
            self._buffers[n_rows] = buffers
        return self._buffers[n_rows]


def _resolve_backend(backend: str, device: torch.device) -> str:
    """``"compiled"`` (numba, CPU only) or ``"torch"``; ``"auto"`` prefers the compiled kernel."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}.")
    if backend == "auto":
        return "compiled" if device.type == "cpu" and compiled_kernel.available() else "torch"
    if backend == "compiled":
        if device.type != "cpu":
            raise ValueError(f"the compiled kernel runs on the CPU only; the device is {device}.")
        if not compiled_kernel.available():
            raise ImportError("the compiled kernel needs numba: pip install numba")
    return backend


def _two_blocks(inputs: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The input blocks as two contiguous float32 tensors (the second possibly empty)."""
    blocks = [_cpu_float32(block) for block in inputs]
    if len(blocks) == 1:
        return blocks[0], blocks[0].new_empty((blocks[0].shape[0], 0))
    if len(blocks) > 2:
        blocks = [torch.cat(blocks[:-1], dim=1), blocks[-1]]
    return blocks[0], blocks[1]


def _cpu_float32(tensor: torch.Tensor) -> torch.Tensor:
    return tensor.detach().to(dtype=torch.float32).contiguous()


def _as_double(values: np.ndarray | torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(values, dtype=torch.float64).cpu()


def _folded_layers(
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    input_shift: torch.Tensor,
    input_scale: torch.Tensor,
    output_shift: torch.Tensor,
    output_scale: torch.Tensor,
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Fold input normalisation into the first layer and output de-normalisation into the last."""
    n_nets = weights[0].shape[0]
    # Input normalisation: W (x - m) / s + b = (W / s) x + (b - W m / s).
    first_weight = weights[0] / input_scale
    first_bias = biases[0] - (weights[0] * (input_shift / input_scale)).sum(-1)
    weights = [first_weight, *weights[1:]]
    biases = [first_bias, *biases[1:]]
    # Output de-normalisation: shift + scale * (W h + b).
    scale = output_scale.reshape(n_nets, 1, 1)
    weights[-1] = weights[-1] * scale
    biases[-1] = biases[-1] * scale[:, :, 0] + output_shift.reshape(n_nets, 1)
    return weights, biases


def _augmented_layers(weights: list[torch.Tensor], biases: list[torch.Tensor]) -> list[torch.Tensor]:
    """Fold the biases into bias-free weights with a constant-1 unit per layer.

    Returns the first layer as ``(n_nets * (h1 + 1), n_in + 1)`` (or ``(n_nets, n_in + 1)``
    without hidden layers) and every later layer as ``(n_nets, out (+1), in + 1)``. The
    extra unit of each hidden layer has weight 1 on the previous constant unit, so it is
    1 after ReLU and carries the next layer's biases.
    """
    n_nets = weights[0].shape[0]
    layers = []
    for index, (weight, bias) in enumerate(zip(weights, biases)):
        last = index == len(weights) - 1
        n_out, n_in = weight.shape[1], weight.shape[2]
        augmented = torch.zeros(n_nets, n_out + (0 if last else 1), n_in + 1, dtype=torch.float64)
        augmented[:, :n_out, :n_in] = weight
        augmented[:, :n_out, n_in] = bias
        if not last:
            augmented[:, n_out, n_in] = 1.0
        layers.append(augmented)
    layers[0] = layers[0].reshape(-1, layers[0].shape[2])
    return layers
