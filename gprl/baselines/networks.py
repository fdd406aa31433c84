"""Neural-network policies as the paper uses them: tanh MLPs whose weights are one flat vector.

Hein, Udluft & Runkler (2018), §5 (MC, CPB, IB results): the MC and CPB policies have "two
hidden layers with tanh activation function and 10 hidden neurons on each layer"; the IB
policy "consists of three separate NNs with one hidden layer, tanh activation functions,
and 20 hidden neurons", one net per action. The paper says nothing of the output layer;
our reading [RECON]: a linear output, scaled to the action range, clipped to the bounds by
the rollout exactly as an equation's action is.

Two forms of the same policy:

* :class:`PolicyBatch` -- many weight vectors at once in torch, shaped like a compiled
  population of equations (:class:`~gprl.search.rollout.ActionSource`), so that
  :meth:`ModelReturn.evaluate_batch <gprl.search.fitness.ModelReturn.evaluate_batch>` scores
  nets on exactly the start states, horizon, discount and inputs equations are scored on;
* :class:`NeuralPolicy` -- one trained net in numpy, callable on observations like a
  :class:`~gprl.policy.Policy`, and writable as the equivalent equation (input
  standardisation and output scaling folded into the first and last layer), whose
  complexity under the paper's weights is what the paper compares (1,581 / 2,471 / 43,617).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gprl.gp.complexity import text_complexity
from gprl.search.inputs import policy_inputs

__all__ = ["NetworkLayout", "NeuralPolicy", "PolicyBatch"]

#: Largest net a saved policy may ask for (checked before any array is built).
MAX_PARAMETERS = 10**7


@dataclass(frozen=True)
class NetworkLayout:
    """Shape of a policy's nets: ``n_nets`` MLPs over the same ``n_inputs``, tanh ``hidden``
    layers, linear outputs; one net for all actions (``n_nets == 1``) or one per action."""

    n_inputs: int
    hidden: tuple[int, ...]
    n_actions: int
    n_nets: int = 1

    def __post_init__(self) -> None:
        for name in ("n_inputs", "n_actions", "n_nets"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}.")
        if any(isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1 for size in self.hidden):
            raise ValueError(f"hidden must be positive layer sizes, got {self.hidden!r}.")
        if self.n_nets not in (1, self.n_actions):
            raise ValueError(f"n_nets must be 1 (one net for all actions) or n_actions ({self.n_actions}), "
                             f"got {self.n_nets}.")
        if self.n_parameters > MAX_PARAMETERS:
            raise ValueError(f"a policy of {self.n_parameters} weights is larger than the limit {MAX_PARAMETERS}.")

    @property
    def outputs_per_net(self) -> int:
        return self.n_actions // self.n_nets

    @property
    def layer_shapes(self) -> list[tuple[int, int]]:
        """(inputs, outputs) of each layer of one net, input layer first."""
        sizes = [self.n_inputs, *self.hidden, self.outputs_per_net]
        return list(zip(sizes[:-1], sizes[1:]))

    @property
    def n_parameters(self) -> int:
        return self.n_nets * sum(n_in * n_out + n_out for n_in, n_out in self.layer_shapes)

    def fan_in(self) -> np.ndarray:
        """Per parameter, the inputs of the neuron it feeds (for initial step sizes ∝ 1/√fan-in)."""
        per_net = np.concatenate([np.full(n_in * n_out + n_out, n_in, dtype=np.float64)
                                  for n_in, n_out in self.layer_shapes])
        return np.tile(per_net, self.n_nets)

    def unpack(self, vectors: Any) -> list[list[tuple[Any, Any]]]:
        """Split ``(batch, n_parameters)`` weights into, per net, per layer ``(W (batch, in, out),
        b (batch, out))`` views (numpy or torch alike)."""
        if vectors.shape[-1] != self.n_parameters:
            raise ValueError(f"weight vectors must have {self.n_parameters} entries, got shape {tuple(vectors.shape)}.")
        nets, offset = [], 0
        for _ in range(self.n_nets):
            layers = []
            for n_in, n_out in self.layer_shapes:
                weights = vectors[:, offset : offset + n_in * n_out].reshape(-1, n_in, n_out)
                offset += n_in * n_out
                layers.append((weights, vectors[:, offset : offset + n_out]))
                offset += n_out
            nets.append(layers)
        return nets

    def to_dict(self) -> dict[str, Any]:
        return {"n_inputs": int(self.n_inputs), "hidden": [int(size) for size in self.hidden],
                "n_actions": int(self.n_actions), "n_nets": int(self.n_nets)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> NetworkLayout:
        hidden = data.get("hidden")
        if not isinstance(hidden, list) or len(hidden) > 16:
            raise ValueError(f"layout.hidden must be a list of at most 16 layer sizes, got {hidden!r:.80}.")
        return cls(data.get("n_inputs"), tuple(hidden), data.get("n_actions"), data.get("n_nets", 1))


@dataclass(frozen=True)
class InputScaling:
    """The affine maps around a net: inputs ``(x - mean) / std``, actions ``center + half_range * y``."""

    mean: np.ndarray
    std: np.ndarray
    center: np.ndarray
    half_range: np.ndarray

    @classmethod
    def fitted(cls, inputs: np.ndarray, action_low: Sequence[float], action_high: Sequence[float]) -> InputScaling:
        """Standardise by the inputs' own statistics (constant inputs keep std 1)."""
        inputs = np.asarray(inputs, dtype=np.float64)
        std = inputs.std(0)
        low, high = np.asarray(action_low, dtype=np.float64), np.asarray(action_high, dtype=np.float64)
        return cls(inputs.mean(0), np.where(std > 1e-12, std, 1.0), (low + high) / 2, (high - low) / 2)


class PolicyBatch:
    """``n`` weight vectors of one layout, evaluated together (an ``ActionSource`` for rollouts)."""

    def __init__(self, layout: NetworkLayout, vectors: torch.Tensor, scaling: InputScaling) -> None:
        self.layout = layout
        self.vectors = vectors
        self.scaling = scaling
        options = {"dtype": vectors.dtype, "device": vectors.device}
        self._mean = torch.as_tensor(scaling.mean, **options)
        self._std = torch.as_tensor(scaling.std, **options)
        self._center = torch.as_tensor(scaling.center, **options).view(1, 1, -1)
        self._half = torch.as_tensor(scaling.half_range, **options).view(1, 1, -1)
        self._nets = layout.unpack(vectors)

    def __len__(self) -> int:
        return len(self.vectors)

    def evaluate(self, inputs: torch.Tensor) -> torch.Tensor:
        """Actions ``(n * n_actions, rows)`` from inputs ``(n, rows, n_inputs)`` (policy ``p`` reads slab ``p``)."""
        if inputs.dim() != 3 or inputs.shape[0] != len(self) or inputs.shape[2] != self.layout.n_inputs:
            raise ValueError(f"inputs must have shape ({len(self)}, rows, {self.layout.n_inputs}), "
                             f"got {tuple(inputs.shape)}.")
        standardised = (inputs.to(self.vectors.dtype) - self._mean) / self._std
        outputs = []
        for layers in self._nets:
            hidden = standardised
            for depth, (weights, bias) in enumerate(layers):
                hidden = torch.baddbmm(bias.unsqueeze(1), hidden, weights)
                if depth < len(layers) - 1:
                    hidden = torch.tanh(hidden)
            outputs.append(hidden)
        actions = torch.cat(outputs, dim=2) * self._half + self._center  # (n, rows, n_actions)
        return actions.permute(0, 2, 1).reshape(len(self) * self.layout.n_actions, -1)

    def subset(self, groups: np.ndarray) -> PolicyBatch:
        index = torch.as_tensor(np.asarray(groups, dtype=np.int64), device=self.vectors.device)
        return PolicyBatch(self.layout, self.vectors.index_select(0, index), self.scaling)


@dataclass(frozen=True)
class NeuralPolicy:
    """One trained net: callable on observations, writable as its equivalent equation.

    Attributes:
        layout, parameters: the nets and their flat weight vector (float64).
        scaling: input standardisation and action scaling around the nets.
        variables: the policy's input names (the state variables, or lagged observations).
        action_low, action_high: the bounds its actions are clipped to.
        normalization: the search's policy-input normalisation ``(mean, std)`` per state
            variable, applied before ``scaling`` (None: raw observations), as a front's.
    """

    layout: NetworkLayout
    parameters: np.ndarray
    scaling: InputScaling
    variables: tuple[str, ...]
    action_low: np.ndarray
    action_high: np.ndarray
    normalization: tuple[np.ndarray, np.ndarray] | None = None
    history: int = 0

    def __str__(self) -> str:
        nets = f"{self.layout.n_nets} nets" if self.layout.n_nets > 1 else "one net"
        return f"NN policy ({nets}, tanh layers {list(self.layout.hidden)}, {self.layout.n_parameters} weights)"

    def raw_outputs(self, inputs: np.ndarray) -> np.ndarray:
        """Unclipped actions ``(n, n_actions)`` from policy inputs ``(n, n_inputs)``."""
        hidden_all = []
        standardised = (np.asarray(inputs, dtype=np.float64) - self.scaling.mean) / self.scaling.std
        for layers in self.layout.unpack(self.parameters.reshape(1, -1)):
            hidden = standardised
            for depth, (weights, bias) in enumerate(layers):
                hidden = hidden @ weights[0] + bias[0]
                if depth < len(layers) - 1:
                    hidden = np.tanh(hidden)
            hidden_all.append(hidden)
        return np.concatenate(hidden_all, axis=1) * self.scaling.half_range + self.scaling.center

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """Clipped actions ``(n, n_actions)`` from states ``(n, d)`` or windows ``(n, H, d)``
        (one observation: ``(n_actions,)``)."""
        observations = np.asarray(observations, dtype=np.float64)
        single = observations.ndim == 1
        batch = observations.reshape(1, -1) if single else observations
        if self.history and batch.ndim == 2:  # flattened windows (n, H * d), lag-major
            batch = batch.reshape(len(batch), self.history, -1)
        inputs = policy_inputs(batch, self.normalization)
        actions = np.clip(self.raw_outputs(inputs), self.action_low, self.action_high)
        return actions[0] if single else actions

    # ------------------------------------------------------------- as an equation
    def folded_layers(self) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """Per net, ``(W (in, out), b (out,))`` per layer with the scaling folded in: the first
        layer reads the raw policy inputs, the last one gives the actions."""
        nets = []
        for net_index, layers in enumerate(self.layout.unpack(self.parameters.reshape(1, -1))):
            folded = [(weights[0].copy(), bias[0].copy()) for weights, bias in layers]
            first_weights, first_bias = folded[0]
            folded[0] = (first_weights / self.scaling.std[:, None],
                         first_bias - (self.scaling.mean / self.scaling.std) @ first_weights)
            outputs = slice(net_index * self.layout.outputs_per_net, (net_index + 1) * self.layout.outputs_per_net)
            half, center = self.scaling.half_range[outputs], self.scaling.center[outputs]
            last_weights, last_bias = folded[-1]
            folded[-1] = (last_weights * half, last_bias * half + center)
            nets.append(folded)
        return nets

    def expression_strings(self) -> tuple[str, ...]:
        """The equivalent equation of each action in the front-format grammar (before clipping)."""
        texts: list[str] = []
        for layers in self.folded_layers():
            terms: list[str] = list(self.variables)
            for depth, (weights, bias) in enumerate(layers):
                hidden = depth < len(layers) - 1
                terms = [_affine_text(weights[:, unit], bias[unit], terms, tanh=hidden) for unit in range(len(bias))]
            texts.extend(terms)
        return tuple(texts)

    def complexity(self, weights: Mapping[str, float] | None = None) -> float:
        """Complexity of the equivalent equation under ``weights`` (the paper's by default)."""
        return text_complexity(self.expression_strings(), self.variables, weights)

    # ------------------------------------------------------------- persistence
    def to_dict(self) -> dict[str, Any]:
        return {
            "layout": self.layout.to_dict(),
            "parameters": self.parameters.tolist(),
            "scaling": {name: getattr(self.scaling, name).tolist() for name in ("mean", "std", "center", "half_range")},
            "variables": list(self.variables),
            "action_low": self.action_low.tolist(),
            "action_high": self.action_high.tolist(),
            "normalization": None if self.normalization is None else [part.tolist() for part in self.normalization],
            "history": int(self.history),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> NeuralPolicy:
        """Rebuild from :meth:`to_dict`; sizes are checked against the layout before arrays are built."""
        layout = NetworkLayout.from_dict(data.get("layout") or {})
        variables = data.get("variables")
        if not isinstance(variables, list) or len(variables) != layout.n_inputs:
            raise ValueError(f"variables must list the layout's {layout.n_inputs} inputs.")
        parameters = _vector(data.get("parameters"), layout.n_parameters, "parameters")
        scaling = data.get("scaling") or {}
        normalization = data.get("normalization")
        return cls(
            layout, parameters,
            InputScaling(*(_vector(scaling.get(name), size, f"scaling.{name}") for name, size in (
                ("mean", layout.n_inputs), ("std", layout.n_inputs), ("center", layout.n_actions),
                ("half_range", layout.n_actions)))),
            tuple(str(name) for name in variables),
            _vector(data.get("action_low"), layout.n_actions, "action_low"),
            _vector(data.get("action_high"), layout.n_actions, "action_high"),
            None if normalization is None else tuple(
                _vector(part, len(part) if isinstance(part, list) and len(part) <= layout.n_inputs else -1,
                        "normalization") for part in normalization),
            _history(data.get("history", 0), layout.n_inputs),
        )


def _affine_text(weights: np.ndarray, bias: float, inputs: Sequence[str], *, tanh: bool) -> str:
    """``w1*x1 + w2*x2 + ... + b`` (in ``tanh(...)`` for a hidden neuron), full precision."""
    text = " + ".join(f"{float(weight)!r}*{_grouped(term)}" for weight, term in zip(weights, inputs))
    text = f"{text} + {float(bias)!r}"
    return f"tanh({text})" if tanh else text


def _grouped(term: str) -> str:
    """A term as a factor: names and calls as they are, sums in parentheses."""
    return f"({term})" if " " in term and not term.startswith("tanh(") else term


def _history(value: Any, n_inputs: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0 or (value and n_inputs % value):
        raise ValueError(f"history must be 0 or a window length dividing the {n_inputs} inputs, got {value!r:.40}.")
    return value


def _vector(values: Any, size: int, name: str) -> np.ndarray:
    if not isinstance(values, list) or len(values) != size:
        got = f"{len(values)} entries" if isinstance(values, list) else type(values).__name__
        raise ValueError(f"{name} must be a list of {size} numbers, got {got}.")
    array = np.asarray(values, dtype=np.float64)
    if not np.isfinite(array).all():
        raise ValueError(f"{name} holds a number that is not finite.")
    return array
