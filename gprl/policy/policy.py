"""Policy: sympy expressions as a callable on observations, with numpy/torch/LaTeX/code exports.

The sympy expression is the canonical form of a policy (one per action dimension); what a
policy does is fixed here once for every form: inputs are normalised as
``(x - mean) / std`` per base variable, each expression is evaluated, a non-finite value is
applied as 0, and the result is clipped to ``[action_low, action_high]``. The numpy and
torch forms are compiled by :mod:`gprl.policy.compile`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy

from gprl.expressions import (
    DEFAULT_DIVISION_EPSILON,
    ProtectedDivision,
    format_expression,
    is_boolean,
    ite,
    lagged_variable_names,
    parse_expression,
    variable_symbol,
)
from gprl.policy.compile import (
    CompiledExpression,
    compile_expression,
    numpy_backend,
    torch_policy_module,
)
from gprl.policy.normalization import Normalization, finite_number

if TYPE_CHECKING:
    import torch

    from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = ["Policy"]


@dataclass(frozen=True)
class Policy:
    """A deterministic policy given by one sympy expression per action dimension.

    Attributes:
        expressions: one number-valued sympy expression per action, over the symbols of
            ``variable_names``.
        variable_names: the full input names, in observation order; with ``history`` > 0
            the lagged names ``{name}_{lag}`` (see :func:`lagged_variable_names`).
        action_low, action_high: bounds the actions are clipped to.
        normalization: ``(x - mean) / std`` per base variable, or None.
        history: number of lags per variable (0: the current observation only).
        division_epsilon: threshold of the protected division in ``expressions``.
        action_names: one name per action (default ``action_0``, ``action_1``, ...).
    """

    expressions: tuple[sympy.Expr, ...]
    variable_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    normalization: Normalization | None = None
    history: int = 0
    division_epsilon: float = DEFAULT_DIVISION_EPSILON
    action_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        set_field = object.__setattr__.__get__(self)
        expressions = self.expressions
        if isinstance(expressions, (sympy.Basic, str)):
            expressions = (expressions,)
        set_field("expressions", tuple(self._checked_expression(e) for e in expressions))
        if isinstance(self.variable_names, str):
            raise TypeError(f"variable_names must be a sequence of names, got the string "
                            f"{self.variable_names!r}.")
        set_field("variable_names", tuple(self.variable_names))
        if isinstance(self.history, bool) or not isinstance(self.history, int) \
                or self.history < 0:
            raise ValueError(f"history must be an int >= 0, got {self.history!r}.")
        self._check_lag_layout()
        n_actions = len(self.expressions)
        if n_actions == 0:
            raise ValueError("a policy needs at least one expression (one per action).")
        for label in ("action_low", "action_high"):
            values = getattr(self, label)
            values = (values,) if isinstance(values, (int, float)) else tuple(values)
            values = tuple(_bound(value, label) for value in values)
            if len(values) != n_actions:
                raise ValueError(f"{label} has {len(values)} values but there are "
                                 f"{n_actions} expressions; give one bound per action.")
            set_field(label, values)
        for low, high in zip(self.action_low, self.action_high):
            if low > high:
                raise ValueError(f"action_low must be <= action_high, got {self.action_low} "
                                 f"and {self.action_high}.")
        epsilon = finite_number(self.division_epsilon, "division_epsilon")
        if epsilon < 0:
            raise ValueError(f"division_epsilon must be >= 0, got {epsilon!r}.")
        set_field("division_epsilon", epsilon)
        set_field("normalization", self._checked_normalization())
        names = self.action_names
        names = tuple(f"action_{i}" for i in range(n_actions)) if names is None else tuple(names)
        if len(names) != n_actions:
            raise ValueError(f"got {len(names)} action_names for {n_actions} expressions.")
        set_field("action_names", names)
        self._check_symbols()

    # ---- validation

    @staticmethod
    def _checked_expression(expr: Any) -> sympy.Expr:
        if isinstance(expr, str):
            raise TypeError(f"expressions must be sympy expressions, got the string {expr!r}; "
                            "use Policy.from_strings(...) to parse text.")
        if isinstance(expr, (int, float)) and not isinstance(expr, bool):
            return sympy.Float(expr) if isinstance(expr, float) else sympy.Integer(expr)
        if not isinstance(expr, sympy.Basic):
            raise TypeError(f"expressions must be sympy expressions, got "
                            f"{type(expr).__name__} {expr!r}.")
        if is_boolean(expr):
            return ite(expr, sympy.S.One, sympy.S.Zero)  # a boolean used as a number
        return expr

    def _check_lag_layout(self) -> None:
        if self.history == 0:
            return
        n_names = len(self.variable_names)
        if n_names % self.history:
            raise ValueError(f"with history={self.history} there must be history x "
                             f"n_variables input names, got {n_names}.")
        base = [name[: -len("_0")] for name in self.variable_names[: n_names // self.history]]
        expected = lagged_variable_names(base, self.history)
        if self.variable_names != expected:
            raise ValueError(f"with history={self.history} the inputs must be named "
                             f"{{name}}_{{lag}}, lag-major: expected {list(expected[:8])}..., "
                             f"got {list(self.variable_names[:8])}...")

    def _checked_normalization(self) -> Normalization | None:
        normalization = self.normalization
        if normalization is None:
            return None
        if isinstance(normalization, Mapping):
            normalization = Normalization.from_dict(normalization)
        if not isinstance(normalization, Normalization):
            raise TypeError(f"normalization must be a Normalization, a dict with 'mean' and "
                            f"'std', or None; got {type(normalization).__name__}.")
        missing = [name for name in self.base_variable_names if name not in normalization.mean]
        if missing:
            raise ValueError(f"normalization lacks mean/std for {missing}; give one per "
                             f"variable ({', '.join(self.base_variable_names)}).")
        return normalization

    def _check_symbols(self) -> None:
        known = set(self.variable_names)
        replaced = []
        for index, expr in enumerate(self.expressions):
            unknown = sorted(s.name for s in expr.free_symbols if s.name not in known)
            if unknown:
                raise ValueError(f"expression {index} ({expr}) uses {unknown}, which are not "
                                 f"inputs of this policy ({', '.join(self.variable_names)}).")
            for division in expr.atoms(ProtectedDivision):
                if division.epsilon != self.division_epsilon:
                    raise ValueError(
                        f"expression {index} uses protected division with epsilon "
                        f"{division.epsilon}, but division_epsilon is {self.division_epsilon}.")
            # Use the canonical (real) symbols, so equal policies compare equal.
            mapping = {s: variable_symbol(s.name) for s in expr.free_symbols
                       if s != variable_symbol(s.name)}
            replaced.append(expr.xreplace(mapping) if mapping else expr)
        object.__setattr__(self, "expressions", tuple(replaced))

    # ---- shapes and names

    @property
    def n_inputs(self) -> int:
        """Number of inputs (variables x lags)."""
        return len(self.variable_names)

    @property
    def n_actions(self) -> int:
        """Number of action dimensions."""
        return len(self.expressions)

    @property
    def base_variable_names(self) -> tuple[str, ...]:
        """The variable names without lag suffix (``variables`` in ``front.json``)."""
        if self.history == 0:
            return self.variable_names
        count = len(self.variable_names) // self.history
        return tuple(name[: -len("_0")] for name in self.variable_names[:count])

    @property
    def expression_strings(self) -> tuple[str, ...]:
        """Each expression in the front-format grammar (parses back to the same policy)."""
        return tuple(format_expression(expr) for expr in self.expressions)

    def __str__(self) -> str:
        try:
            return "; ".join(self.expression_strings)
        except ValueError:  # a user primitive outside the grammar: sympy's own notation
            return "; ".join(str(expr) for expr in self.expressions)

    def to_latex(self) -> str:
        """LaTeX of the expressions: the bare expression for one action, else an
        ``aligned`` block ``name &= expression``."""
        if self.n_actions == 1:
            return sympy.latex(self.expressions[0])
        rows = [rf"\mathrm{{{_latex_name(name)}}} &= {sympy.latex(expr)}"
                for name, expr in zip(self.action_names, self.expressions)]
        return r"\begin{aligned} " + r" \\ ".join(rows) + r" \end{aligned}"

    # ---- evaluation

    @cached_property
    def _input_offsets(self) -> tuple[np.ndarray, np.ndarray]:
        if self.normalization is None:
            return np.zeros(self.n_inputs), np.ones(self.n_inputs)
        base = self.base_variable_names * max(self.history, 1)
        mean = np.array([self.normalization.mean[name] for name in base])
        std = np.array([self.normalization.std[name] for name in base])
        return mean, std

    @property
    def input_mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        """Per input (``variable_names`` order), the mean and std it is normalised by
        (zeros and ones without normalisation); copies."""
        mean, std = self._input_offsets
        return mean.copy(), std.copy()

    @cached_property
    def _numpy_functions(self) -> tuple[CompiledExpression, ...]:
        columns = {name: index for index, name in enumerate(self.variable_names)}
        backend = numpy_backend()
        return tuple(compile_expression(expr, columns, backend) for expr in self.expressions)

    def _as_input_matrix(self, observations: Any) -> tuple[np.ndarray, bool]:
        inputs = np.asarray(observations, dtype=np.float64)
        single = inputs.ndim == 1
        if single:
            inputs = inputs[None, :]
        elif inputs.ndim == 3 and self.history > 0:
            inputs = inputs.reshape(inputs.shape[0], -1)  # (n, history, d) windows, lag-major
        if inputs.ndim != 2 or inputs.shape[1] != self.n_inputs:
            raise ValueError(
                f"observations must have shape (n, {self.n_inputs}) or ({self.n_inputs},) with "
                f"columns {', '.join(self.variable_names[:8])}"
                f"{', ...' if self.n_inputs > 8 else ''}; got shape {np.shape(observations)}."
            )
        return inputs, single

    def raw_outputs(self, observations: np.ndarray) -> np.ndarray:
        """The expressions' values on (normalised) observations, before clipping: (n, n_actions)."""
        inputs, single = self._as_input_matrix(observations)
        mean, std = self._input_offsets
        inputs = (inputs - mean) / std
        with np.errstate(all="ignore"):
            values = [np.broadcast_to(np.asarray(function(inputs), dtype=np.float64),
                                      (inputs.shape[0],)) for function in self._numpy_functions]
        outputs = np.stack(values, axis=1)
        return outputs[0] if single else outputs

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """Actions for observations ``(n, n_inputs)`` -> ``(n, n_actions)``; a single
        observation ``(n_inputs,)`` gives ``(n_actions,)``. With history > 0, windows
        ``(n, history, n_variables)`` are accepted too."""
        outputs = self.raw_outputs(observations)
        outputs = np.where(np.isfinite(outputs), outputs, 0.0)
        return np.clip(outputs, np.array(self.action_low), np.array(self.action_high))

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """Actions for an observation (or a batch), shaped as stable-baselines3's ``predict``.

        The policy is deterministic and has no recurrent state, so ``state``,
        ``episode_start`` and ``deterministic`` are accepted for drop-in use and ignored.

        Returns:
            ``(actions, None)``: actions ``(n_actions,)`` for one observation, ``(n,
            n_actions)`` for a batch, clipped to the action bounds.
        """
        return self(np.asarray(observation, dtype=np.float64)), None

    def save(self, path: str | os.PathLike[str], *, benchmark: str | None = None) -> Path:
        """Write the policy as a ``gprl-policy/1`` JSON file (docs/front-format.md), atomically."""
        from gprl.atomic import write_text_atomically
        from gprl.front_format import encode_policy

        return write_text_atomically(Path(path), encode_policy(self, benchmark))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Policy:
        """Read a policy written by :meth:`save`; its expressions are parsed, never evaluated.

        Raises:
            FileNotFoundError: no such file.
            ValueError: not a ``gprl-policy/1`` file, or an invalid key or expression; the
                message names the file and the key.
        """
        from gprl.front_format import decode_policy

        path = Path(path)
        policy, _ = decode_policy(path.read_text(encoding="utf-8"), f"policy file {str(path)!r}")
        return policy

    def to_numpy(self) -> Callable[[np.ndarray], np.ndarray]:
        """A standalone numpy function observations ``(n, n_inputs)`` -> actions
        ``(n, n_actions)``, with the policy's normalisation, non-finite handling and clipping.

        It holds compiled closures only (no sympy at call time), so it is cheap to call in
        a loop; calling the policy itself does the same with input checks.
        """
        functions = self._numpy_functions
        mean, std = self._input_offsets
        low, high = np.array(self.action_low), np.array(self.action_high)

        def policy_actions(observations: np.ndarray) -> np.ndarray:
            inputs = (np.asarray(observations, dtype=np.float64) - mean) / std
            single = inputs.ndim == 1
            inputs = inputs[None, :] if single else inputs
            with np.errstate(all="ignore"):
                outputs = np.stack([np.broadcast_to(np.asarray(f(inputs), dtype=np.float64),
                                                    (inputs.shape[0],)) for f in functions],
                                   axis=1)
            outputs = np.clip(np.where(np.isfinite(outputs), outputs, 0.0), low, high)
            return outputs[0] if single else outputs

        return policy_actions

    def to_python(self, name: str = "policy") -> str:
        """Source of a standalone module defining ``name(observations)`` with numpy only; it
        computes this policy's actions bit for bit (:mod:`gprl.export.python_code`)."""
        from gprl.export import export_policy

        return export_policy(self, "python", name=name)

    def to_c(self, name: str = "gprl_policy") -> str:
        """A C99 function ``void name(const double observation[N], double action[M])``
        computing this policy's actions (:mod:`gprl.export.c_code`)."""
        from gprl.export import export_policy

        return export_policy(self, "c", name=name)

    def to_structured_text(self, name: str = "GPRL_POLICY") -> str:
        """An IEC 61131-3 Structured Text ``FUNCTION_BLOCK`` computing this policy's actions,
        for PLCs (:mod:`gprl.export.structured_text`)."""
        from gprl.export import export_policy

        return export_policy(self, "st", name=name)

    def to_torch(self) -> torch.nn.Module:
        """A ``torch.nn.Module`` observations ``(n, n_inputs)`` -> actions ``(n, n_actions)``,
        with the same normalisation, non-finite handling and clipping; keeps the dtype."""
        return torch_policy_module(self)

    # ---- construction

    @classmethod
    def from_tree(
        cls,
        individual: Sequence[Any],
        primitive_set: PolicyPrimitiveSet,
        *,
        action_low: Sequence[float] | float,
        action_high: Sequence[float] | float,
        normalization: Normalization | Mapping[str, Any] | None = None,
        history: int = 0,
        action_names: Sequence[str] | None = None,
    ) -> Policy:
        """A policy from a GP individual (one tree per action) or a single tree.

        Constants are folded first (exactly); the primitive set gives the input names and
        the division epsilon.
        """
        from deap import gp

        from gprl.gp.folding import fold_constants
        from gprl.gp.sympy_bridge import tree_to_sympy

        trees = [individual] if isinstance(individual, gp.PrimitiveTree) else list(individual)
        expressions = tuple(
            tree_to_sympy(fold_constants(tree, primitive_set), primitive_set) for tree in trees
        )
        return cls(
            expressions,
            tuple(primitive_set.variable_names),
            _as_bounds(action_low, len(trees)),
            _as_bounds(action_high, len(trees)),
            normalization=normalization,
            history=history,
            division_epsilon=primitive_set.division_epsilon,
            action_names=None if action_names is None else tuple(action_names),
        )

    @classmethod
    def from_strings(
        cls,
        expressions: Sequence[str] | str,
        variables: Sequence[str],
        *,
        action_low: Sequence[float] | float,
        action_high: Sequence[float] | float,
        history: int = 0,
        normalization: Normalization | Mapping[str, Any] | None = None,
        division_epsilon: float = DEFAULT_DIVISION_EPSILON,
        action_names: Sequence[str] | None = None,
    ) -> Policy:
        """A policy from front-format expressions (parsed, never evaluated).

        Args:
            expressions: one expression per action (a single string for one action).
            variables: the base variable names; with ``history`` > 0 the expressions use
                the lagged names ``{name}_{lag}``.

        Raises:
            ValueError: an expression outside the grammar, naming the token and position.
        """
        texts = (expressions,) if isinstance(expressions, str) else tuple(expressions)
        names = lagged_variable_names(tuple(variables), history)
        parsed = []
        for index, text in enumerate(texts):
            try:
                parsed.append(parse_expression(text, names, division_epsilon=division_epsilon))
            except ValueError as error:
                prefix = f"expression {index}: " if len(texts) > 1 else ""
                raise ValueError(prefix + str(error)) from None
        return cls(
            tuple(parsed), names, _as_bounds(action_low, len(texts)),
            _as_bounds(action_high, len(texts)), normalization=normalization,
            history=history, division_epsilon=division_epsilon,
            action_names=None if action_names is None else tuple(action_names),
        )

    def __getstate__(self) -> dict[str, Any]:
        # Compiled closures are caches: drop them, they are rebuilt on first use.
        return {key: value for key, value in self.__dict__.items() if not key.startswith("_")}


def _latex_name(name: str) -> str:
    return name.replace("_", r"\_")


def _bound(value: object, label: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{label} values must be numbers, got {type(value).__name__} {value!r}.")
    if math.isnan(float(value)):
        raise ValueError(f"{label} values must not be nan.")
    return float(value)


def _as_bounds(values: Sequence[float] | float, count: int) -> tuple[float, ...]:
    if isinstance(values, (int, float, np.integer, np.floating)) and not isinstance(values, bool):
        return (float(values),) * count
    return tuple(values)

