"""The Pareto front of policies: what a search returns, ``save()`` writes and ``load_front`` reads.

A :class:`ParetoFront` is an immutable value: entries sorted by complexity, each the best
policy found at its complexity that beats every simpler one, plus everything needed to
deploy or re-score them without restating it (benchmark, variable and action names, action
bounds, history, input normalisation, protected-division epsilon, the complexity weights
the complexities were measured with, and how the returns were scored). A front saved and
loaded again compares equal to the original; only the GP trees (kept while in memory, for
further search) do not travel through the file.

Tables for people (``table()``, ``to_latex()``, the Jupyter display) print constants to 4
significant digits; ``to_frame()`` and the file keep them exact.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy

from gprl.atomic import write_text_atomically
from gprl.expressions import DEFAULT_DIVISION_EPSILON, format_expression
from gprl.front_format import decode_front, encode_front
from gprl.policy import Normalization, Policy

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["FrontEntry", "ParetoFront", "load_front"]

DISPLAY_DIGITS = 4


@dataclass(frozen=True)
class FrontEntry:
    """One policy of a front.

    Attributes:
        complexity: the policy's complexity (summed over its action expressions).
        model_return: its fitness: the return on the world model.
        policy: the deployable policy.
        trees: the GP trees it came from, while in memory (not compared, not saved).
        member_returns: with an ensemble world model, the return on each member (saved as
            ``member_returns`` in front.json); None otherwise.
    """

    complexity: float
    model_return: float
    policy: Policy
    trees: tuple[Any, ...] = field(default=(), compare=False, repr=False)
    member_returns: tuple[float, ...] | None = None

    @property
    def member_spread(self) -> float | None:
        """Standard deviation of the return across ensemble members (None without members):
        how far the models that fit the data equally well disagree on this policy."""
        if self.member_returns is None or len(self.member_returns) < 2:
            return None
        return float(np.std(self.member_returns, ddof=1))

    @property
    def expression(self) -> str:
        """All action expressions in one string, separated by ``"; "`` (exact constants)."""
        return str(self.policy)

    def display_expression(self, digits: int = DISPLAY_DIGITS) -> str:
        """The expressions with constants rounded to ``digits`` significant digits."""
        return "; ".join(_rounded_text(expr, digits) for expr in self.policy.expressions)


@dataclass(frozen=True, eq=True)
class ParetoFront:
    """An immutable front of policies, sorted by complexity; ``front[c]`` is the entry of complexity c.

    Iterating gives the entries (:class:`FrontEntry`), from the simplest; ``len(front)`` is
    their number and ``front.entries[i]`` the i-th.
    """

    entries: tuple[FrontEntry, ...]
    benchmark: str | None
    variables: tuple[str, ...]
    actions: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    history: int = 0
    normalization: Normalization | None = None
    division_epsilon: float = DEFAULT_DIVISION_EPSILON
    complexity_weights: Mapping[str, float] = field(default_factory=dict)
    fitness_info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        entries = tuple(self.entries)
        for entry in entries:
            if not isinstance(entry, FrontEntry):
                raise TypeError(f"a ParetoFront holds FrontEntry objects, got {type(entry).__name__}.")
        complexities = [entry.complexity for entry in entries]
        if len(set(complexities)) != len(complexities):
            repeated = sorted(c for c, count in Counter(complexities).items() if count > 1)
            raise ValueError(f"a front has one entry per complexity, but complexities {repeated[:8]} occur more than once.")
        set_field = object.__setattr__.__get__(self)
        set_field("entries", tuple(sorted(entries, key=lambda entry: entry.complexity)))
        for name in ("variables", "actions"):
            set_field(name, tuple(getattr(self, name)))
        for name in ("action_low", "action_high"):
            set_field(name, tuple(float(value) for value in getattr(self, name)))
        set_field("complexity_weights", dict(self.complexity_weights))
        set_field("fitness_info", dict(self.fitness_info))

    # ---- access
    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[FrontEntry]:
        return iter(self.entries)

    def __getitem__(self, complexity: float) -> FrontEntry:
        for entry in self.entries:
            if entry.complexity == complexity:
                return entry
        raise KeyError(
            f"no entry of complexity {complexity!r}; the front has complexities "
            f"{self.complexities} (front.entries[i] gives the i-th entry)."
        )

    def __contains__(self, complexity: object) -> bool:
        return any(entry.complexity == complexity for entry in self.entries)

    __hash__ = None  # type: ignore[assignment]  # holds dicts: a value, but not hashable

    @property
    def complexities(self) -> tuple[float, ...]:
        """The entries' complexities, increasing."""
        return tuple(entry.complexity for entry in self.entries)

    @property
    def policies(self) -> tuple[Policy, ...]:
        """The policies, by increasing complexity."""
        return tuple(entry.policy for entry in self.entries)

    def select(self, *, max_complexity: float | None = None, min_return: float | None = None) -> FrontEntry:
        """Pick an entry as an expert would.

        With ``min_return``: the simplest entry whose model return reaches it. Otherwise the
        entry with the highest model return among those up to ``max_complexity`` (all when
        omitted); the simpler of equals.

        Raises:
            ValueError: no entry qualifies; the message says what the front offers.
        """
        allowed = [e for e in self.entries if max_complexity is None or e.complexity <= max_complexity]
        if min_return is not None:
            allowed = [e for e in allowed if e.model_return >= min_return]
            if allowed:
                return allowed[0]
        if not allowed:
            best = max((e.model_return for e in self.entries), default=math.nan)
            raise ValueError(
                f"no entry with complexity <= {max_complexity} and model return >= {min_return}; "
                f"the front has complexities {self.complexities} and a best return of {best:.6g}."
            )
        return max(allowed, key=lambda entry: entry.model_return)

    def best(self, max_complexity: float | None = None) -> FrontEntry:
        """The entry with the highest model return up to ``max_complexity`` (see :meth:`select`)."""
        return self.select(max_complexity=max_complexity)

    # ---- files
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the front as ``front.json`` (``gprl-front/1``, docs/front-format.md), atomically."""
        rows = [(entry.complexity, entry.model_return, entry.policy, entry.member_returns) for entry in self.entries]
        return write_text_atomically(Path(path), encode_front(self._metadata(), rows))

    def _metadata(self) -> dict[str, Any]:
        return {
            "benchmark": self.benchmark, "variables": self.variables, "actions": self.actions,
            "action_low": self.action_low, "action_high": self.action_high, "history": self.history,
            "normalization": self.normalization, "division_epsilon": self.division_epsilon,
            "complexity_weights": self.complexity_weights, "fitness_info": self.fitness_info,
        }

    # ---- tables and plots
    def to_frame(self) -> pd.DataFrame:
        """A tidy table: complexity, model_return, expression (exact constants)."""
        import pandas as pd

        columns = {
            "complexity": [entry.complexity for entry in self.entries],
            "model_return": [float(entry.model_return) for entry in self.entries],
        }
        if self.has_member_returns:
            columns["member_spread"] = [entry.member_spread for entry in self.entries]
            columns["member_return_min"] = [min(entry.member_returns or [np.nan]) for entry in self.entries]
            columns["member_return_max"] = [max(entry.member_returns or [np.nan]) for entry in self.entries]
        columns["expression"] = [entry.expression for entry in self.entries]
        return pd.DataFrame(columns)

    @property
    def has_member_returns(self) -> bool:
        """Whether the entries were also scored on each member of an ensemble model."""
        return any(entry.member_returns is not None for entry in self.entries)

    def table(self, digits: int = DISPLAY_DIGITS) -> str:
        """A plain-text table for terminals and logs; constants to ``digits`` significant digits."""
        spread = self.has_member_returns
        rows = [("complexity", "model_return", *(("member_spread",) if spread else ()), "expression")]
        for e in self.entries:
            spread_text = (f"{e.member_spread:.3g}" if e.member_spread is not None else "-",) if spread else ()
            rows.append((f"{e.complexity:g}", f"{e.model_return:.6g}", *spread_text, e.display_expression(digits)))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
        return "\n".join("  ".join(f"{cell:>{width}}" for cell, width in zip(row, widths)) + f"  {row[-1]}"
                         for row in rows)

    def __str__(self) -> str:
        return self.table()

    def __repr__(self) -> str:
        return (f"ParetoFront({len(self)} entries, benchmark={self.benchmark!r}, "
                f"complexities={list(self.complexities)})")

    def to_latex(self, digits: int = DISPLAY_DIGITS) -> str:
        """A LaTeX ``tabular``, one row per entry, the policy in math mode."""
        lines = [r"\begin{tabular}{rrl}", r"complexity & model return & policy \\", r"\hline"]
        for entry in self.entries:
            latex = _rounded_policy(entry.policy, digits).to_latex()
            lines.append(f"{entry.complexity:g} & {entry.model_return:.6g} & ${latex}$ \\\\")
        lines.append(r"\end{tabular}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        """The Jupyter display: a header line and a table with LaTeX-rendered policies."""
        import html

        where = f" for {html.escape(self.benchmark)}" if self.benchmark else ""
        rows = "".join(
            f"<tr><td>{e.complexity:g}</td><td>{e.model_return:.6g}</td>"
            f"<td>${html.escape(_rounded_policy(e.policy, DISPLAY_DIGITS).to_latex())}$</td></tr>"
            for e in self.entries
        )
        return (f"<p><b>Pareto front</b>{where}: {len(self)} policies over "
                f"{html.escape(', '.join(self.variables))}</p><table><thead><tr><th>complexity</th>"
                f"<th>model return</th><th>policy</th></tr></thead><tbody>{rows}</tbody></table>")

    def plot(self, ax: Any = None, *, real: pd.DataFrame | None = None, label: str | None = None) -> Any:
        """Complexity against model return as a step line (and real return, from ``evaluate``).

        Args:
            ax: a matplotlib ``Axes`` (default: a new figure's).
            real: the table ``gprl.evaluate(front, ...)`` returned, to draw ``real_return`` too.

        Returns:
            The ``Axes``.
        """
        try:
            import matplotlib.pyplot as plt
        except ImportError as error:  # pragma: no cover - matplotlib is a dependency
            raise ImportError("front.plot() needs matplotlib: pip install matplotlib") from error
        if ax is None:
            _, ax = plt.subplots(figsize=(6, 4))
        ax.step(self.complexities, [e.model_return for e in self.entries], where="post", marker="o",
                label=label or "model return")
        if self.has_member_returns:  # the range of the ensemble members' returns per entry
            scored = [e for e in self.entries if e.member_returns is not None]
            low = [e.model_return - min(e.member_returns) for e in scored]
            high = [max(e.member_returns) - e.model_return for e in scored]
            ax.errorbar([e.complexity for e in scored], [e.model_return for e in scored],
                        yerr=[np.maximum(low, 0), np.maximum(high, 0)], fmt="none", capsize=3, alpha=0.7,
                        label="ensemble members' range")
        if real is not None:
            ax.plot(real["complexity"], real["real_return"], marker="s", linestyle="--", label="real return")
        ax.set_xlabel("complexity")
        ax.set_ylabel("return")
        ax.set_title(f"Pareto front{f' ({self.benchmark})' if self.benchmark else ''}")
        ax.legend()
        return ax


def load_front(path: str | os.PathLike[str]) -> ParetoFront:
    """Read and validate a ``front.json``; expressions are parsed, never evaluated.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not JSON, a wrong format tag, a missing or ill-typed key, or an invalid
            entry; the message names the file, the key or ``entries[i]`` and the problem.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    source = f"front file {str(path)!r}"
    metadata, rows = decode_front(text, source)
    entries = tuple(FrontEntry(complexity, model_return, policy, member_returns=members)
                    for complexity, model_return, policy, members in rows)
    try:
        return ParetoFront(entries, **metadata)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None


def _rounded_text(expr: sympy.Expr, digits: int) -> str:
    rounded = _rounded(expr, digits)
    try:
        return format_expression(rounded)
    except ValueError:  # a user primitive outside the grammar: sympy's own notation
        return str(rounded)


def _rounded(expr: sympy.Expr, digits: int) -> sympy.Expr:
    floats = expr.atoms(sympy.Float)
    return expr.xreplace({value: sympy.Float(float(f"{float(value):.{digits}g}")) for value in floats})


def _rounded_policy(policy: Policy, digits: int) -> Policy:
    import dataclasses

    return dataclasses.replace(policy, expressions=tuple(_rounded(e, digits) for e in policy.expressions))

