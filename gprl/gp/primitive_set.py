"""The primitive set: the variables, functions and terminals a policy tree may use.

:class:`PolicyPrimitiveSet` wraps a DEAP typed primitive set with what every other module
needs to know about it, and answers at which heights a subtree of each type can be
completed, so generation never runs into a type without terminals.
:func:`default_primitive_set` builds the paper's set, or a subset chosen by node name.

Node names (``node.name``) are fixed by the team contract: ``add sub mul div tanh abs
if_then_else gt lt and_ or_`` for functions, ``true``/``false`` for the boolean terminals,
``z`` for ephemeral constants (:class:`~gprl.gp.primitive.Constant`, value in
``node.value``) and the variable names themselves for the state variables (``node.value``
is the name string).
"""

from __future__ import annotations

import difflib
import keyword
import math
import types
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from deap import gp

from gprl.gp.builtins import BUILTIN_PRIMITIVE_NAMES, builtin_primitives
from gprl.gp.primitive import (
    CONSTANT_NAME,
    NAME_PATTERN,
    Constant,
    Primitive,
    check_counterparts,
    type_label,
)

__all__ = [
    "BOOLEAN_TERMINAL_NAMES",
    "DEFAULT_NAMES",
    "PolicyPrimitiveSet",
    "default_primitive_set",
]

BOOLEAN_TERMINAL_NAMES = ("true", "false")
#: Everything ``default_primitive_set(include=..., exclude=...)`` can choose from.
DEFAULT_NAMES = BUILTIN_PRIMITIVE_NAMES + BOOLEAN_TERMINAL_NAMES + (CONSTANT_NAME,)

# Words that mean something in the front-format grammar, in sympy printing or in the
# complexity table; a variable or user primitive with one of these names would be ambiguous.
_RESERVED_NAMES = frozenset(
    set(keyword.kwlist)
    | set(DEFAULT_NAMES)
    | {"tanh", "abs", "if", "variable", "constant", "inf", "nan"}
)


class PolicyPrimitiveSet:
    """A DEAP typed primitive set plus the metadata every other module needs.

    Holds the variables (renamed DEAP arguments, in observation order), the function
    :class:`Primitive` objects by node name, optional ``true``/``false`` terminals and the
    ephemeral :class:`Constant`. It also answers, per type, at which tree heights a subtree
    of that type can be completed, so generation never runs into a type without terminals.

    Attributes:
        pset: the ``deap.gp.PrimitiveSetTyped`` (root type ``float``).
        variable_names: the state variables, in the order of the observation columns.
        constant_range: ``(low, high)`` for new constants.
        division_epsilon: the protected-division threshold.
    """

    def __init__(
        self,
        variable_names: Sequence[str],
        *,
        constant_range: tuple[float, float] = (-20.0, 20.0),
        division_epsilon: float = 1e-6,
    ) -> None:
        self.variable_names = _checked_variable_names(variable_names)
        low, high = (float(v) for v in constant_range)
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ValueError(f"constant_range must be finite (low, high) with low <= high, "
                             f"got {constant_range!r}.")
        self.constant_range = (low, high)
        if not (isinstance(division_epsilon, (int, float)) and division_epsilon >= 0
                and math.isfinite(division_epsilon)):
            raise ValueError(f"division_epsilon must be a finite number >= 0, "
                             f"got {division_epsilon!r}.")
        self.division_epsilon = float(division_epsilon)
        self.pset = gp.PrimitiveSetTyped("policy", [float] * len(self.variable_names), float)
        renames = dict(zip(self.pset.arguments, self.variable_names))
        self.pset.renameArguments(**renames)
        for name in self.variable_names:
            # DEAP renames the value but leaves node.name == "ARG0"; the contract wants the name.
            self.pset.mapping[name].name = name
        self._variable_index = {name: i for i, name in enumerate(self.variable_names)}
        self._primitives: dict[str, Primitive] = {}
        self._boolean_terminals: dict[str, gp.Terminal] = {}
        self.has_constants = False
        self._heights: dict[type, list[bool]] = {}
        self._cache: dict[tuple, Any] = {}
        self._validated = False

    # -- building ------------------------------------------------------------------------

    def add_primitive(self, primitive: Primitive) -> None:
        """Add a function node (built-in or user-defined) after checking its sympy/torch forms.

        Raises:
            TypeError: not a :class:`Primitive`, or a form returns the wrong type.
            ValueError: the name is taken, or the sympy/torch forms disagree with numpy.
        """
        if not isinstance(primitive, Primitive):
            raise TypeError(f"add_primitive expects a gprl.gp.primitive.Primitive, got "
                            f"{type(primitive).__name__} {primitive!r}.")
        self._check_new_name(primitive.name, "primitive")
        if primitive.name in BUILTIN_PRIMITIVE_NAMES:
            expected = builtin_primitives(self.division_epsilon)[primitive.name]
            if (primitive.input_types, primitive.output_type) != (
                    expected.input_types, expected.output_type):
                raise ValueError(f"primitive {primitive.name!r} is a built-in name; its types "
                                 f"must be ({type_label(expected.input_types)}) -> "
                                 f"{type_label([expected.output_type])}. Rename yours.")
        else:
            check_counterparts(primitive)
        self._add_checked(primitive)

    def _add_checked(self, primitive: Primitive) -> None:
        self.pset.addPrimitive(primitive.numpy, list(primitive.input_types),
                               primitive.output_type, name=primitive.name)
        self._primitives[primitive.name] = primitive
        self._invalidate()

    def add_boolean_terminals(self, names: Iterable[str] = BOOLEAN_TERMINAL_NAMES) -> None:
        """Add the ``true`` and/or ``false`` terminals (``node.value`` is the Python bool)."""
        for name in names:
            if name not in BOOLEAN_TERMINAL_NAMES:
                raise ValueError(f"boolean terminals are named 'true' and 'false', got {name!r}.")
            self._check_new_name(name, "terminal")
            terminal = gp.Terminal(name == "true", False, bool)  # prints True / False
            terminal.name = name
            self.pset._add(terminal)  # DEAP's addTerminal would name it "True"
            self.pset.context[name] = name == "true"
            self.pset.terms_count += 1
            self._boolean_terminals[name] = terminal
        self._invalidate()

    def add_constants(self) -> None:
        """Add the ephemeral constant ``z``, drawn from ``constant_range`` when generated."""
        if self.has_constants:
            raise ValueError("this primitive set already has the ephemeral constant 'z'.")
        self.pset._add(Constant)
        self.pset.terms_count += 1
        self.has_constants = True
        self._invalidate()

    def _check_new_name(self, name: str, kind: str) -> None:
        if name in self.pset.mapping:
            raise ValueError(f"{kind} name {name!r} is already used in this primitive set "
                             f"(variables: {', '.join(self.variable_names)}); choose another.")
        # Built-in node names may be added (e.g. to put "div" back); other reserved words not.
        if name in _RESERVED_NAMES and name not in DEFAULT_NAMES:
            raise ValueError(f"{kind} name {name!r} is reserved by the front-format grammar or "
                             f"the complexity table; choose another.")

    def _invalidate(self) -> None:
        self._heights = {}
        self._cache = {}
        self._validated = False

    # -- lookups -------------------------------------------------------------------------

    @property
    def primitives(self) -> Mapping[str, Primitive]:
        """Function nodes by node name (read-only view, includes user primitives)."""
        return types.MappingProxyType(self._primitives)

    @property
    def boolean_terminal_names(self) -> tuple[str, ...]:
        """The boolean terminals present (``"true"``/``"false"``)."""
        return tuple(self._boolean_terminals)

    def variable_index(self, name: str) -> int:
        """Column of variable ``name`` in the observation."""
        try:
            return self._variable_index[name]
        except KeyError:
            raise ValueError(f"unknown variable {name!r}; variables are "
                             f"{', '.join(self.variable_names)}.") from None

    def is_variable(self, node: Any) -> bool:
        """Whether a tree node is one of this set's variables."""
        return node.arity == 0 and not isinstance(node, Constant) and \
            node.name in self._variable_index

    def functions(self, output_type: type) -> list[gp.Primitive]:
        """The DEAP function nodes returning ``output_type``."""
        return list(self.pset.primitives.get(output_type, ()))

    def terminals(self, output_type: type) -> list[Any]:
        """The DEAP terminals of ``output_type`` (the :class:`Constant` class stands for ``z``)."""
        return list(self.pset.terminals.get(output_type, ()))

    def terminal_names(self) -> tuple[str, ...]:
        """Names of all terminals: variables, then ``true``/``false``, then ``z`` if present."""
        return (*self.variable_names, *self._boolean_terminals,
                *((CONSTANT_NAME,) if self.has_constants else ()))

    # -- feasibility ---------------------------------------------------------------------

    def reachable_types(self) -> list[type]:
        """Types that can occur in a tree: the root type and every argument type below it."""
        found, frontier = [float], [float]
        while frontier:
            type_ = frontier.pop()
            for node in self.functions(type_):
                for argument in node.args:
                    if argument not in found:
                        found.append(argument)
                        frontier.append(argument)
        return found

    def can_complete(self, output_type: type, height: int) -> bool:
        """Whether some subtree returning ``output_type`` has height exactly ``height``."""
        if height < 0:
            return False
        self._extend_heights(height)
        return self._heights.get(output_type, [False] * (height + 1))[height]

    def minimum_depth(self, output_type: type, limit: int = 64) -> int | None:
        """Smallest height of a subtree returning ``output_type`` (None: impossible)."""
        for height in range(limit + 1):
            if self.can_complete(output_type, height):
                return height
        return None

    def feasible_heights(self, output_type: type, max_height: int) -> tuple[int, ...]:
        """All heights ``0..max_height`` at which ``output_type`` can be completed."""
        key = ("heights", output_type, max_height)
        if key not in self._cache:
            self._cache[key] = tuple(
                h for h in range(max_height + 1) if self.can_complete(output_type, h)
            )
        return self._cache[key]

    def designated_children(self, node: gp.Primitive, height: int) -> tuple[int, ...]:
        """Argument positions that may carry the deepest path of ``node`` at ``height``.

        The designated child must complete at exactly ``height - 1``; every other child at
        some height in ``[0, height - 1]``.
        """
        positions = []
        for position, argument in enumerate(node.args):
            if not self.can_complete(argument, height - 1):
                continue
            others = (a for p, a in enumerate(node.args) if p != position)
            if all(self.feasible_heights(a, height - 1) for a in others):
                positions.append(position)
        return tuple(positions)

    def function_choices(self, output_type: type,
                         height: int) -> tuple[tuple[gp.Primitive, tuple[int, ...]], ...]:
        """Functions returning ``output_type`` that root a subtree of exactly ``height``.

        Each comes with its feasible designated-child positions (see
        :meth:`designated_children`). Cached, because generation asks for it at every node.
        """
        key = ("choices", output_type, height)
        if key not in self._cache:
            choices = []
            if height >= 1:
                for node in self.functions(output_type):
                    positions = self.designated_children(node, height)
                    if positions:
                        choices.append((node, positions))
            self._cache[key] = tuple(choices)
        return self._cache[key]

    def _extend_heights(self, height: int) -> None:
        all_types = {float, bool}
        if not self._heights:
            self._heights = {t: [bool(self.terminals(t))] for t in all_types}
        while len(self._heights[float]) <= height:
            level = len(self._heights[float])  # next height to decide
            below = {t: any(self._heights[t]) for t in all_types}  # some height <= level - 1
            previous = {t: self._heights[t][level - 1] for t in all_types}
            for type_ in all_types:
                possible = any(
                    any(previous[a] and all(below[b] for q, b in enumerate(node.args) if q != p)
                        for p, a in enumerate(node.args))
                    for node in self.functions(type_)
                )
                self._heights[type_].append(possible)

    def validate(self) -> None:
        """Check that every type reachable from the root can be completed into a tree.

        Raises:
            ValueError: naming the type and the primitives that need it.
        """
        if self._validated:
            return
        for type_ in self.reachable_types():
            if self.minimum_depth(type_, limit=4) is None:
                users = sorted(node.name for t in (float, bool) for node in self.functions(t)
                               if type_ in node.args)
                producers = ", ".join(n for n in ("gt", "lt", "true", "false")
                                      if type_ is bool) or "a terminal"
                raise ValueError(
                    f"no tree of type {type_label([type_])} can be completed with this "
                    f"primitive set, but {', '.join(users)} need(s) one; include {producers}, "
                    f"or exclude {', '.join(users)}."
                )
        self._validated = True

    def __repr__(self) -> str:
        names = [*self._primitives, *self._boolean_terminals]
        names += [CONSTANT_NAME] if self.has_constants else []
        return (f"PolicyPrimitiveSet(variables={list(self.variable_names)}, "
                f"nodes={names}, constant_range={self.constant_range})")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_heights"] = {}
        state["_cache"] = {}
        return state


def _checked_variable_names(variable_names: Sequence[str]) -> tuple[str, ...]:
    if isinstance(variable_names, str):
        raise TypeError(f"variable_names must be a sequence of names, got the string "
                        f"{variable_names!r}; write ({variable_names!r},).")
    names = tuple(variable_names)
    if not names:
        raise ValueError("variable_names is empty; a policy needs at least one input variable.")
    for name in names:
        if not isinstance(name, str) or not NAME_PATTERN.match(name):
            raise ValueError(f"variable names must be identifiers (letters, digits, _), "
                             f"got {name!r}.")
        if name in _RESERVED_NAMES:
            raise ValueError(f"variable name {name!r} is reserved (a node name or a word of "
                             f"the front-format grammar); rename the variable.")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"variable names must be unique, got duplicates {duplicates}.")
    return names


def default_primitive_set(
    variable_names: Sequence[str],
    *,
    include: Iterable[str] | None = None,
    exclude: Iterable[str] | None = None,
    constant_range: tuple[float, float] = (-20.0, 20.0),
    division_epsilon: float = 1e-6,
) -> PolicyPrimitiveSet:
    """Build the paper's primitive set, or the subset chosen by node name.

    Args:
        variable_names: the policy's inputs, in observation order.
        include: node names to use (default: all of :data:`DEFAULT_NAMES`).
        exclude: node names to drop from ``include``.

    Raises:
        ValueError: an unknown node name (with close matches), or a selection in which a
            needed type cannot be completed (e.g. ``if_then_else`` without any boolean source).
    """
    chosen = list(DEFAULT_NAMES if include is None else _checked_names(include, "include"))
    dropped = set() if exclude is None else set(_checked_names(exclude, "exclude"))
    chosen = [name for name in chosen if name not in dropped]
    primitive_set = PolicyPrimitiveSet(
        variable_names, constant_range=constant_range, division_epsilon=division_epsilon
    )
    builtins = builtin_primitives(primitive_set.division_epsilon)
    for name in BUILTIN_PRIMITIVE_NAMES:
        if name in chosen:
            primitive_set._add_checked(builtins[name])  # built-ins are tested, skip sympy checks
    booleans = [name for name in BOOLEAN_TERMINAL_NAMES if name in chosen]
    if booleans:
        primitive_set.add_boolean_terminals(booleans)
    if CONSTANT_NAME in chosen:
        primitive_set.add_constants()
    primitive_set.validate()
    return primitive_set


def _checked_names(names: Iterable[str], argument: str) -> list[str]:
    if isinstance(names, str):
        raise TypeError(f"{argument} must be a collection of node names, got the string "
                        f"{names!r}; write [{names!r}].")
    names = list(names)
    for name in names:
        if name not in DEFAULT_NAMES:
            close = difflib.get_close_matches(str(name), DEFAULT_NAMES, n=3, cutoff=0.5)
            hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise ValueError(f"{argument} names an unknown node {name!r}.{hint} "
                             f"Available: {', '.join(DEFAULT_NAMES)}.")
    return names
